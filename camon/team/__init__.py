"""The team: the leadership state machine (`leadership`, pure, with its
merging rules in `merge`) and the runtime that drives it over the bus
(`runtime`, with the CAMON consultation in `consult` and the baseline
organizations in `baselines`)."""

from camon.team.leadership import Consultation, Leadership, Timing
from camon.team.runtime import RuntimeStats, TeamRuntime

__all__ = ["Consultation", "Leadership", "RuntimeStats", "TeamRuntime", "Timing"]
