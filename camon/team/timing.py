"""The leadership's timing rules, on the clock given as `now` (seconds in
realtime, rounds in lockstep): `Timing`, and `Consultation`, the timing of
one decision. Pure: tested without sleeping."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Timing:
    """The leadership's timing rules. Those marked `now` are in units of the
    clock given as `now`: seconds in realtime, rounds in lockstep (see
    `Timing.lockstep`); the others are seconds of the wall clock."""

    confirm_s: float = 1.0  # now: a grant with no claim from its grantee by then is taken back
    # now: asks a robot serves from one asker per unit of `now` at most (a
    # consultation makes at most a few, one step a few at most): a flood in a
    # robot's name is refused beyond it, so grants, each up to N epochs
    # further, cannot outrun `epoch_rate`.
    ask_burst: int = 400
    max_epoch_jump: int = 1024  # a claim further above the highest epoch seen is refused, plus ...
    # ... per unit of `now` since the robot last accepted a claim, times the
    # team size squared: what the team can legitimately have advanced
    # meanwhile (every robot's asks at `ask_burst`, each granted N epochs
    # further, twice over for take-backs, refutations and takeovers).
    epoch_rate: float = 800.0
    supersede_after: int = 4  # asks in a row that a live holder leaves unanswered ...
    supersede_window_s: float = 1.0  # now: ... over at least this long: the holder is superseded
    ask_timeout_s: float = 1.5  # one ask; a busy leader on a loaded machine still answers within it
    decide_deadline_s: float = 4.0  # now: a consultation not served by then: the robot acts on its own proposal
    max_asks: int | None = None  # a consultation's asks at most (None: only the deadline)
    backoff_s: tuple[float, float] = (0.001, 0.2)  # between unanswered asks: first, doubling up to the second
    no_leader_wait_s: float = 0.05  # between checks while no leader has claimed yet

    @classmethod
    def lockstep(cls) -> Timing:
        """Lockstep in turns: `now` is the round, and a consultation happens
        within one robot's turn (no round passes while it waits), so it ends
        after a number of asks, not at a deadline. The ask's own timeout is
        long: only a hung robot leaves an ask unanswered (a dead one's token
        goes, and its asks end then), and a short one would make the episode
        depend on the machine's load."""
        return cls(confirm_s=2, ask_burst=8, epoch_rate=16.0, supersede_window_s=0, ask_timeout_s=10.0,
                   decide_deadline_s=1, max_asks=6, backoff_s=(0.001, 0.05))


class Consultation:
    """The timing of one decision (a member's proposal until it is served,
    the deadline passes or its asks are used up), on the clock given as `now`."""

    def __init__(self, timing: Timing, now: float):
        self.deadline = now + timing.decide_deadline_s
        self._wait, self._max = timing.backoff_s
        self._max_asks = timing.max_asks
        self.asks = 0

    def open(self, now: float) -> bool:
        """Whether another ask may go out (each call counts one)."""
        self.asks += 1
        return now < self.deadline and (self._max_asks is None or self.asks <= self._max_asks)

    def backoff(self) -> float:
        """How long to wait before the next ask (doubling each time)."""
        wait = self._wait
        self._wait = min(self._max, wait * 2)
        return wait
