"""One robot's configuration, typed: `RobotConfig` holds every setting of
`camon-agent` with its default and its validation, once. The command parses
into it (`from_args`), the launcher turns one into the command's flags
(`argv`), and the in-process team builds one directly."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from camon.protocol import DescriberName, Keys, Organization, PlannerName

POLICIES = ("camon", "random-walk", "scripted")


@dataclass
class RobotConfig:
    id: int
    team: str = "default"
    policy: str = "camon"  # camon (the full robot) or a map-less test policy
    organization: str = "camon"
    planner: str = "commonsense"
    describer: str = "semantic"
    llm_base_url: str | None = None
    llm_model: str | None = None
    context_tokens: int | None = None  # the planner's prompt budget (camon.planning.budget)
    conversation: str | None = None  # a JSON-lines file of this robot's prompts and answers
    seed: int | None = None  # of the robot's own random choices (default: the episode's)
    wait_s: float = 120.0  # for the simulator's episode
    obs_timeout_s: float = 120.0  # mid-episode, without an observation: the simulator is gone
    stay: bool = False  # serve episode after episode
    goto: tuple[float, float] | None = None  # walk to this point and hold, in place of the search (a scenario)

    def validate(self) -> None:
        if self.id < 0:
            raise ValueError(f"--id must be >= 0, got {self.id}")
        Keys(self.team)
        if self.policy not in POLICIES:
            raise ValueError(f"--policy must be one of {', '.join(POLICIES)}, got {self.policy!r}")
        Organization.parse(self.organization)  # each a ValueError that names the choices
        PlannerName.parse(self.planner)
        DescriberName.parse(self.describer)
        if "openai" in (self.planner, self.describer) and not (self.llm_base_url and self.llm_model):
            raise ValueError("--planner openai and --describer openai need --llm-base-url and --llm-model")
        if self.context_tokens is not None and self.context_tokens < 1:
            raise ValueError(f"--context-tokens must be positive, got {self.context_tokens}")
        if self.obs_timeout_s <= 0:
            raise ValueError(f"--obs-timeout must be positive, got {self.obs_timeout_s}")

    @classmethod
    def from_args(cls, a: argparse.Namespace) -> RobotConfig:
        return cls(id=a.id, team=a.team, policy=a.policy, organization=a.organization, planner=a.planner,
                   describer=a.describer, llm_base_url=a.llm_base_url, llm_model=a.llm_model,
                   context_tokens=a.context_tokens, conversation=a.conversation, seed=a.seed, wait_s=a.wait,
                   obs_timeout_s=a.obs_timeout, stay=a.stay, goto=a.goto)

    def argv(self) -> list[str]:
        """`camon-agent`'s flags for this configuration, endpoints apart."""
        out = ["--id", str(self.id), "--team", self.team, "--policy", self.policy]
        out += ["--stay"] if self.stay else (["--seed", str(self.seed)] if self.seed is not None else [])
        if self.policy != "camon":
            return out
        out += ["--organization", self.organization, "--planner", self.planner, "--describer", self.describer]
        if self.conversation:
            out += ["--conversation", self.conversation]
        if self.llm_base_url:
            out += ["--llm-base-url", self.llm_base_url]
        if self.llm_model:
            out += ["--llm-model", self.llm_model]
        if self.context_tokens:
            out += ["--context-tokens", str(self.context_tokens)]
        if self.wait_s != RobotConfig.wait_s:
            out += ["--wait", str(self.wait_s)]
        if self.obs_timeout_s != RobotConfig.obs_timeout_s:
            out += ["--obs-timeout", str(self.obs_timeout_s)]
        if self.goto is not None:
            out += ["--goto", f"{self.goto[0]},{self.goto[1]}"]
        return out


def point(text: str) -> tuple[float, float]:
    """An argparse type: x,y in metres, finite, or a clear error."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected finite x,y, got {text!r}")
    return x, y


def positive_int(text: str) -> int:
    """An argparse type: a whole number above zero, or a clear error."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be positive, got {n}")
    return n


def add_team_args(p: argparse.ArgumentParser) -> None:
    """How a team decides and with what model: the flags `camon run` and
    `camon-agent` share, with the choices and defaults of `RobotConfig`."""
    d = RobotConfig(id=0)
    p.add_argument("--organization", default=d.organization, choices=Organization.choices(),
                   help="how the team decides (default camon: the migrating leader)")
    p.add_argument("--planner", default=d.planner, choices=PlannerName.choices(),
                   help="commonsense (embedded, no network, default) or openai (any OpenAI-compatible endpoint)")
    p.add_argument("--describer", default=d.describer, choices=DescriberName.choices(),
                   help="room descriptions: semantic (from the map, default) or openai (a vision model on the last "
                        "frame of each room's panorama, falling back to semantic; uses --llm-base-url/--llm-model)")
    p.add_argument("--llm-base-url", help="for --planner openai: the API root, e.g. http://127.0.0.1:8000/v1")
    p.add_argument("--llm-model", help="for --planner openai: the model name")
    p.add_argument("--context-tokens", type=positive_int, metavar="N",
                   help="a prompt longer than N tokens (o200k_base) is shortened: oldest conversation turns first, "
                        "then the rooms least likely to hold a remaining goal; counted (default: no limit)")
