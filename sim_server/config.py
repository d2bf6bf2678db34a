"""The simulator's configuration, typed: `SimConfig` holds every setting of
`camon-sim` with its default and its validation, once. The command parses
into it (`from_args`), the launcher turns one into the command's flags
(`argv`), and the in-process team builds one directly."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from camon.protocol import Camera, Keys, check_episode

CLOCKS = ("lockstep", "realtime")


@dataclass
class SimConfig:
    team: str = "default"
    clock: str = "lockstep"  # lockstep: the simulator's turns; realtime: as fast as robots act
    width: int = 320  # camera, pixels
    height: int = 240
    frame_hz: float = 2.0  # the top-down sim/frame stream (0: off)
    join_timeout_s: float = 60.0  # after a reset, robots that never joined are retired
    rejoin_grace_s: float = 20.0  # every robot gone at once: wait this long for them to come back
    # An episode started at once (`--seed`), else the simulator waits for a reset.
    seed: int | None = None
    agents: int = 3
    goals: int = 4
    house: str = "medium"
    max_steps: int = 500

    def validate(self) -> None:
        Keys(self.team)
        if self.clock not in CLOCKS:
            raise ValueError(f"--clock must be lockstep or realtime, got {self.clock!r}")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(f"--width and --height must be 16..4096, got {self.width}x{self.height}")
        if self.frame_hz < 0 or self.join_timeout_s <= 0 or self.rejoin_grace_s < 0:
            raise ValueError("--frame-hz and --rejoin-grace must be >= 0 and --join-timeout positive")
        if self.seed is not None:
            check_episode(agents=self.agents, seed=self.seed, goals=self.goals, max_steps=self.max_steps,
                          house=self.house)

    @property
    def camera(self) -> Camera:
        return Camera(width=self.width, height=self.height)

    def world(self):
        """The `WorldConfig` of the world this describes."""
        from sim_server.world import WorldConfig

        return WorldConfig(num_robots=self.agents, num_goals=self.goals, max_steps=self.max_steps, camera=self.camera)

    @classmethod
    def from_args(cls, a: argparse.Namespace) -> SimConfig:
        return cls(team=a.team, clock=a.clock, width=a.width, height=a.height, frame_hz=a.frame_hz,
                   join_timeout_s=a.join_timeout, rejoin_grace_s=a.rejoin_grace, seed=a.seed, agents=a.agents,
                   goals=a.goals, house=a.house, max_steps=a.max_steps)

    def argv(self) -> list[str]:
        """`camon-sim`'s flags for this configuration, endpoints apart."""
        d = SimConfig()
        out = ["--team", self.team, "--clock", self.clock, "--frame-hz", str(self.frame_hz)]
        for flag, value, default in (("--width", self.width, d.width), ("--height", self.height, d.height),
                                     ("--join-timeout", self.join_timeout_s, d.join_timeout_s),
                                     ("--rejoin-grace", self.rejoin_grace_s, d.rejoin_grace_s)):
            if value != default:
                out += [flag, str(value)]
        if self.seed is not None:
            out += ["--seed", str(self.seed), "--agents", str(self.agents), "--goals", str(self.goals),
                    "--house", self.house, "--max-steps", str(self.max_steps)]
        return out
