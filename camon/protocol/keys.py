"""The key space of a team: every key starts with camon/<team>/.

`Keys` gives the absolute keys the simulator and the tools use, `TeamKeys`
the keys of the team's own conversation, relative to the root as the bus
names them.
"""

from __future__ import annotations


class Keys:
    """The keyspace of one team: every key starts with camon/<team>/."""

    def __init__(self, team: str = "default"):
        if not team or any(c in team for c in "/*$#?") or team.strip() != team:
            raise ValueError(f"invalid team name {team!r}: use letters, digits, '-' or '_'")
        self.team = team
        self.root = f"camon/{team}"

    @property
    def episode(self) -> str:
        return f"{self.root}/sim/episode"

    @property
    def score(self) -> str:
        return f"{self.root}/sim/score"

    @property
    def frame(self) -> str:
        return f"{self.root}/sim/frame"

    @property
    def alive_sim(self) -> str:
        return f"{self.root}/alive/sim"

    def alive_agent(self, rid: int | str = "*") -> str:
        return f"{self.root}/alive/agent/{rid}"

    def act(self, rid: int | str = "*") -> str:
        return f"{self.root}/agent/{rid}/act"

    def obs(self, rid: int | str) -> str:
        return f"{self.root}/agent/{rid}/obs"

    @property
    def reset(self) -> str:
        return f"{self.root}/sim/reset"

    def observe(self, rid: int | str = "*") -> str:
        return f"{self.root}/agent/{rid}/observe"

    @staticmethod
    def robot_of(key: str) -> int | None:
        """The robot id in a key like .../agent/<id>/act or .../alive/agent/<id>."""
        parts = str(key).split("/")
        for i, p in enumerate(parts[:-1]):
            if p == "agent":
                try:
                    return int(parts[i + 1])
                except ValueError:
                    return None
        return None


# Team keys relative to the root, as the bus names them. Whoever puts or
# asks names itself as the last part of the key, so that a router's access
# control (deploy/secure/) can let robot N write only under keys ending in N:
# the identity comes from the transport, and receivers check it against the
# payload.


class TeamKeys:
    EPISODE = "sim/episode"
    RESET = "sim/reset"
    SCORE = "sim/score"
    FRAME = "sim/frame"
    ALIVE_SIM = "alive/sim"
    ALIVE_AGENTS = "alive/agent/*"
    CLAIMS = "leader/claim/*"
    LEADER_ASKS = "leader/ask/*"
    FINDINGS = "team/finding/*"
    TRAFFIC = "team/traffic/*"
    MAPS = "team/map/*"
    UNMAPS = "team/unmap/*"

    @staticmethod
    def alive_agent(robot: int | str) -> str:
        return f"alive/agent/{robot}"

    @staticmethod
    def obs(robot: int | str) -> str:
        return f"agent/{robot}/obs"

    @staticmethod
    def act(robot: int | str) -> str:
        return f"agent/{robot}/act"

    @staticmethod
    def observe(robot: int | str) -> str:
        return f"agent/{robot}/observe"

    @staticmethod
    def claim(holder: int) -> str:
        return f"leader/claim/{holder}"

    @staticmethod
    def leader_ask(asker: int) -> str:
        return f"leader/ask/{asker}"

    @staticmethod
    def ask(target: int | str, asker: int | str) -> str:
        """A direct ask: a recovery, the fixed leader, a broadcast round."""
        return f"agent/{target}/ask/{asker}"

    @staticmethod
    def interrupt(target: int | str, sender: int | str) -> str:
        return f"agent/{target}/interrupt/{sender}"

    @staticmethod
    def finding(robot: int | str) -> str:
        return f"team/finding/{robot}"

    @staticmethod
    def traffic(robot: int | str) -> str:
        return f"team/traffic/{robot}"

    @staticmethod
    def map(robot: int | str) -> str:
        return f"team/map/{robot}"

    @staticmethod
    def unmap(robot: int | str) -> str:
        return f"team/unmap/{robot}"

    @staticmethod
    def telemetry(robot: int | str) -> str:
        return f"telemetry/{robot}"

    @staticmethod
    def sender(key: str) -> int | None:
        """The id a key ends with (the party that put or asked), or None."""
        last = str(key).rsplit("/", 1)[-1]
        return int(last) if last.isdigit() and len(last) < 6 else None


def wire_kind(key: str) -> str:
    """The kind of a message from its key (camon/<team>/...)."""
    parts = key.split("/")[2:]
    if not parts:
        return "other"
    if parts[0] == "agent" and len(parts) >= 3:
        return parts[2]  # obs, act, interrupt
    if parts[0] == "leader":
        return "claim" if len(parts) >= 2 and parts[1] == "claim" else "leader"
    if parts[0] in ("sim", "team") and len(parts) >= 2:
        return parts[1]  # score, frame, finding, traffic
    return parts[0]  # telemetry, alive
