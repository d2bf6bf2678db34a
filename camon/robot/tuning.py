"""The robot's tuning constants, shared by the parts of its loop."""

REACH_M = 0.95  # call `found` this near to the mapped surface (the simulator allows 1 m to the footprint)
VISIBLE_PX = 20
ROOM_DONE = 0.9
ROOMS_EVERY = 10  # steps between room segmentations
DECISION_BACKOFF_STEPS = 8  # after a decision with nothing to go for, explore this long before the next
PANORAMA_TURNS = 12
RETRY_NEW_CELLS = 200  # a goal instance given up on is tried again after this much new map near it (0.5 m2)
POINT_STEPS = 30  # sent to a room it has not mapped: walk there this long before asking again
HOLD_RECHECK_STEPS = 25  # holding still with nothing left: look again (targets given up on forgiven) this often
