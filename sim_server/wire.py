"""The world's state as the wire's messages: an observation, the score, the
top-down frame (camon.protocol), built the same way for every receiver."""

from __future__ import annotations

from collections.abc import Mapping

import cv2

from camon.protocol import Frame, Observation, RobotScore, Score
from sim_server.plan import PlanView
from sim_server.world import Observation as WorldObservation
from sim_server.world import World


def observation_message(episode: int, o: WorldObservation) -> Observation:
    return Observation.from_arrays(
        o.rgb, o.depth, o.semantic, o.instance,
        episode=episode, robot=o.robot, step=o.step, x=o.pose.x, y=o.pose.y, yaw=o.pose.yaw, collided=o.collided,
        found=None if o.found is None else o.found.success,
        found_category=None if o.found is None else o.found.category, done=o.done,
    )


def score_message(w: World, episode: int, round: int, done: bool, dropped: Mapping[str, int]) -> Score:
    m = w.score()
    return Score(
        episode=episode, round=round, done=done, goals=list(w.goals), found=list(m.pop("found", [])),
        metrics={k: float(v) for k, v in m.items()},
        robots=[RobotScore(id=r.id, steps=r.steps, path_length=r.path_length, collisions=r.collisions,
                           alive=r.alive, x=r.pose.x, y=r.pose.y, yaw=r.pose.yaw, steps_by_cause=dict(r.by_cause),
                           teammate_collisions=r.teammate_collisions) for r in w.robots.values()],
        dropped=dict(dropped),
    )


def frame_message(plan: PlanView, w: World, episode: int, round: int) -> Frame | None:
    """The plan with the robots and the goals found drawn in, as a JPEG
    (None if it would not encode)."""
    img = plan.with_robots([(r.id, r.pose.x, r.pose.y, r.pose.yaw) for r in w.robots.values()],
                           goals_found=[inst for (_, _, inst) in w.found.values()])
    ok, jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
    if not ok:
        return None
    b = w.house.bounds
    return Frame(episode=episode, round=round, jpeg=jpeg.tobytes(), x0=b.x0, y0=b.y0, px_per_m=plan.s,
                 margin=plan.m, width=plan.w, height=plan.h)
