"""The robot's tuning constants, shared by the parts of its loop."""

from camon.protocol.settings import SEARCHED

REACH_M = 0.95  # call `found` this near to the mapped surface (the simulator allows 1 m to the footprint)
VISIBLE_PX = 20
REACH_MIN_M = 0.65  # a `found` that failed at the edge of reach is tried again at most this near

ROOM_DONE = SEARCHED  # a room this explored is searched
ROOM_WORTH_MIN = 0.05  # ... and one where no goal left is likelier than this in its unseen part
ROOMS_EVERY = 10  # steps between room segmentations
DECISION_BACKOFF_STEPS = 8  # after a decision with nothing to go for, explore this long before the next
PANORAMA_TURNS = 12
PANORAMA_RANGE_M = 3.0  # a look around counts the unknown floor this far
PANORAMA_UNKNOWN_CELLS = 10  # a direction worth turning to: this many unknown cells along its ray (0.5 m)
RETRY_NEW_CELLS = 200  # a goal instance given up on is tried again after this much new map near it (0.5 m2)
POINT_STEPS = 30  # sent to a room it has not mapped: walk there this long before asking again
FINE_STEPS = 60  # a way the coarse grid lost: plan on the map's own cells this long
HOLD_RECHECK_STEPS = 25  # holding still with nothing left: look again (targets given up on forgiven) this often
TEAMMATE_MEMORY_STEPS = 30  # a teammate seen this recently still counts where it was seen
TEAMMATE_NEARER_M = 0.5  # a frontier a teammate is this much nearer to (straight line) is its own
TEAMMATE_PENALTY_M = 3.0  # ... and costs this much more to go to (so the team spreads out)
TURN_COST_M = 0.75  # a frontier costs this much more per 30-degree turn to face it (tuned: 0.25, 0.5, 0.75, 1.0)
TEAM_ROOM_NEAR_M = 3.0  # a frontier this near a room only teammates mapped costs that much more too ...
TEAM_ROOM_SEEN = 0.5  # ... once they have seen this share of it
YIELD_WITHIN_M = 0.55  # a teammate this near just ahead is waited for (a step forward would touch it)
YIELD_MAX_STEPS = 4  # ... for a drawn 1 to this many steps in a row
