"""What a robot knows its team has found and seen, and on whose word.

Any Zenoh client can put on a robot's finding key, claim or ask in its name,
so a message is never proof of a find. The proof is the simulator's score:
a goal counts as found for this robot when it found it itself or when the
latest score shows it. A find a teammate, a claim's S_g or an ask's status
tells of that the score does not show is held as doubted (counted once, as
`found_unconfirmed`) and taken when a score shows it. The simulator
publishes a round's score before that round's observations, so a true find
is always shown by the time anyone can tell of it: honest episodes never
doubt. Before any score (a team without a simulator), a find is taken on
the teller's word.

A sighting has no such proof, so the robot named refutes it: it knows what
it said on its own key, and answers a finding in its name that it did not
say with the truth for that goal (what it last said, or `refuted`): at once,
or, if it answered for that goal this round already, at its next step, so a
flood is answered at most twice a round per goal and the last word is true.
Teammates then forget the refuted sighting and fall back on the one it
overwrote."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable

from camon.protocol import Finding, Score, encode

Point = tuple[float, float]
TOLD_MAX = 256  # the findings a robot remembers having said (a few per goal in an episode)


class TeamKnowledge:
    def __init__(self, me: int, goals: Iterable[str], episode: int | None = None):
        self.me = me
        self.goals = set(goals)
        self.episode = episode
        self.found: set[str] = set()
        self.found_rounds: dict[str, int] = {}  # goal -> this robot's round when it first knew
        # Goals a teammate saw and goes for: goal -> (robot, where it saw it),
        # and each goal's sightings in order, the one before a refuted one.
        self.sightings: dict[str, tuple[int, Point | None]] = {}
        self._sighted_by: dict[str, list[tuple[int, Point | None]]] = {}
        self.score_found: set[str] | None = None  # the latest score's finds (None: no score yet)
        self.doubted: set[str] = set()
        self.told: deque[bytes] = deque(maxlen=TOLD_MAX)
        self._last_told: dict[str, Finding] = {}
        self._refuted_at: dict[str, int] = {}
        self._owed: set[str] = set()

    # ------------------------------------------------------------- finds

    def know_found(self, goals: Iterable[str], round: int, *, own: bool = False,
                   count: Callable[[str], None] = lambda reason: None) -> None:
        """Goals found by the team, from whichever message told this robot
        first; unless `own`, only those the score shows."""
        new = set(goals) - self.found
        if not new:
            return
        if not own and self.score_found is not None:
            doubtful = new - self.score_found
            for _ in doubtful - self.doubted:
                count("found_unconfirmed")
            self.doubted |= doubtful
            new -= doubtful
        for g in new:
            self.found_rounds.setdefault(g, round)
            self.sightings.pop(g, None)
            self._sighted_by.pop(g, None)
        self.found |= new
        self.doubted -= new

    def on_score(self, score: Score, round: int) -> bool:
        """The simulator's score (the ground truth of finds); False for
        another episode's."""
        if self.episode is not None and score.episode != self.episode:
            return False
        self.score_found = set(score.found) & self.goals
        if self.doubted & self.score_found:
            self.know_found(self.doubted & self.score_found, round)
        return True

    # ------------------------------------------------------------- sightings

    def sighted(self, robot: int, goal: str, where: Point | None) -> None:
        if goal in self.found:
            return
        seen = [s for s in self._sighted_by.get(goal, []) if s[0] != robot]
        seen.append((robot, where))
        self._sighted_by[goal] = seen[-16:]
        self.sightings[goal] = (robot, where)

    def gave_up(self, robot: int, goal: str) -> None:
        if self.sightings.get(goal, (None,))[0] == robot:
            del self.sightings[goal]
            self._sighted_by.pop(goal, None)

    def refuted(self, robot: int, goal: str) -> None:
        """`robot` never said it saw `goal`: forget that, and go back to the
        sighting it overwrote."""
        seen = [s for s in self._sighted_by.get(goal, []) if s[0] != robot]
        self._sighted_by[goal] = seen
        if self.sightings.get(goal, (None,))[0] == robot:
            if seen:
                self.sightings[goal] = seen[-1]
            else:
                del self.sightings[goal]

    # ------------------------------------------------------------- our own word

    def said(self, finding: Finding) -> bytes:
        """What this robot puts on its finding key, remembered."""
        payload = encode(finding)
        self.told.append(payload)
        self._last_told[finding.category] = finding
        return payload

    def answer_to(self, payload: bytes, finding: Finding, round: int) -> Finding | None:
        """A finding in this robot's name back from the bus: None if it said
        it; else the refutation to put now, or None when this goal was
        answered this round already (owed: `owed_answers` gives it at the
        next step, so the last word is always the truth)."""
        if payload in self.told:
            return None
        if self._refuted_at.get(finding.category) == round:
            self._owed.add(finding.category)
            return None
        self._refuted_at[finding.category] = round
        return self._truth(finding.category, round)

    def owed_answers(self, round: int) -> list[Finding]:
        owed, self._owed = sorted(self._owed), set()
        for goal in owed:
            self._refuted_at[goal] = round
        return [self._truth(goal, round) for goal in owed]

    def _truth(self, goal: str, round: int) -> Finding:
        last = self._last_told.get(goal)
        if last is not None and last.kind in ("found", "sighted"):
            return last
        return Finding(robot=self.me, category=goal, kind="refuted", round=round)
