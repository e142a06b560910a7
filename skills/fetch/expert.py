"""The scripted expert: reads the ground truth (object poses, label images) and emits the
gold action in OWMM-Agent's JSON, the same form a VLM must produce.

Decision rule (one action per call):
  not holding the target:
    target visible in the head view and within reach   -> pick(box of its pixels)
    the object's scene frame was just retrieved         -> nav_to_point(box of the object in it)
    target visible but out of reach                     -> nav_to_point(box in the head view)
    otherwise                                           -> search_scene_frame(object's frame)
  holding it: the same with the goal receptacle's free place spot, ending in place(box).
Boxes come from the label image (visible pixels only), in 0..1000 of the image they refer to.
"""
from __future__ import annotations

import json
import math

import numpy as np

from skills.fetch.geometry import Intrinsics, project
from skills.fetch.policies import PrivilegedObservation
from vlm.fetch.owmm_schema import pixels_to_box

REACH = 0.80  # base-to-target horizontal distance under which the expert manipulates [m]
MIN_PIXELS = 30  # a target needs this many visible pixels to be "seen"
SPOT_HALF = 14  # half size of the place / nav box around a spot [px]


def label_box(label: np.ndarray, value: int) -> tuple[tuple[int, int, int, int], int] | None:
    """Pixel box (u1, v1, u2, v2) of a label value and its pixel count, or None."""
    mask = label == value
    n = int(mask.sum())
    if n == 0:
        return None
    vs, us = np.nonzero(mask)
    return (int(us.min()), int(vs.min()), int(us.max()) + 1, int(vs.max()) + 1), n


class ExpertPolicy:
    """Gold actions from ground truth. Constructed by the station builder. A privileged
    policy (skills/fetch/policies.PrivilegedPolicy): it has no `decide(Observation)`."""

    name = "expert"

    def __init__(self, *, episode, plant, object_bodies, furniture_bodies, intrinsics: Intrinsics,
                 place_spot, fetch_instance):
        self._ep = episode
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._target = object_bodies[episode.target]
        self._target_label = int(self._target.index())
        self._goal_label = int(furniture_bodies[episode.goal_receptacle].index())
        self._K = intrinsics
        self._spot = np.asarray(place_spot, dtype=float)
        self._fetch = fetch_instance
        obj = episode.target_object
        f = episode.home.furniture_named(episode.start_receptacle)
        self._start_z = f.height + obj.height / 2
        self.names = dict(obj=obj.name, rec=episode.start_receptacle, goal=episode.goal_receptacle)

    # -- ground truth -------------------------------------------------------------------
    def _truth(self, obs: PrivilegedObservation):
        self._plant.SetPositionsAndVelocities(self._context, obs.world_state)
        p_obj = self._plant.EvalBodyPoseInWorld(self._context, self._target).translation()
        return p_obj, obs.robot_q[:3]

    def holding(self, obs: PrivilegedObservation) -> bool:
        return bool(obs.status.holding)

    # -- boxes ----------------------------------------------------------------------------
    def _spot_box(self, label, depth, X_WC):
        u, v, z = project(self._K, X_WC, self._spot)
        if not (np.isfinite(u) and SPOT_HALF <= u < self._K.width - SPOT_HALF
                and SPOT_HALF <= v < self._K.height - SPOT_HALF):
            return None
        iu, iv = int(round(u)), int(round(v))
        if label[iv, iu] != self._goal_label or abs(depth[iv, iu] - z) > 0.05:
            return None  # occluded
        return pixels_to_box(iu - SPOT_HALF, iv - SPOT_HALF, iu + SPOT_HALF + 1, iv + SPOT_HALF + 1,
                             self._K.width, self._K.height)

    def _object_box(self, label):
        r = label_box(label, self._target_label)
        if r is None or r[1] < MIN_PIXELS:
            return None
        (u1, v1, u2, v2), _ = r
        return pixels_to_box(u1, v1, u2, v2, self._K.width, self._K.height)

    # -- policy ---------------------------------------------------------------------------
    def decide_privileged(self, obs: PrivilegedObservation) -> str:
        p_obj, base = self._truth(obs)
        status = obs.status
        g = obs.pose_graph
        n = self.names
        if not self.holding(obs):
            k = g.index_of("start_receptacle")
            ego_box = self._object_box(obs.label)
            dist = math.hypot(p_obj[0] - base[0], p_obj[1] - base[1])
            retry = self._last_failed(status, "pick")
            if ego_box is not None and dist <= REACH and not retry:
                return self._reply("pick", ego_box,
                                   f"I am close to the {n['rec']} and the {n['obj']} is in my view "
                                   "within reach of my arm, so I pick it up.",
                                   f"I reached the {n['rec']} and picked up the {n['obj']}.")
            frame = g.frame(status.reference_frame) if status.reference_frame else None
            if frame is not None and frame.index == k:
                box = self._object_box(frame.label)
                if box is None:
                    box = self._spot_or_furniture_box(frame, self._ep.start_receptacle)
                return self._reply("nav_to_point", box,
                                   f"Image-{k} shows the {n['rec']} with the {n['obj']}; "
                                   "I navigate to the marked point.",
                                   f"I am on my way to the {n['rec']} to pick up the {n['obj']}.")
            if ego_box is not None:
                return self._reply("nav_to_point", ego_box,
                                   f"I can see the {n['obj']} but it is out of reach; I move closer.",
                                   f"I am getting closer to the {n['obj']} on the {n['rec']}.")
            return self._reply("search_scene_frame", k,
                               f"I have to find the {n['rec']} where the {n['obj']} is; Image-{k} shows it.",
                               f"I am looking for the {n['rec']} to pick up the {n['obj']}.")
        k = g.index_of("goal_receptacle")
        ego_box = self._spot_box(obs.label, obs.depth, obs.X_WC)
        dist = math.hypot(self._spot[0] - base[0], self._spot[1] - base[1])
        if ego_box is not None and dist <= REACH and not self._last_failed(status, "place"):
            return self._reply("place", ego_box,
                               f"I am holding the {n['obj']} and the {n['goal']} is within reach, so I place it there.",
                               f"I placed the {n['obj']} on the {n['goal']}; the task is finished.")
        frame = g.frame(status.reference_frame) if status.reference_frame else None
        if frame is not None and frame.index == k:
            box = self._spot_box(frame.label, frame.depth, frame.X_WC)
            if box is None:
                box = self._spot_or_furniture_box(frame, self._ep.goal_receptacle)
            return self._reply("nav_to_point", box,
                               f"Image-{k} shows the {n['goal']}; I navigate there with the {n['obj']}.",
                               f"I picked up the {n['obj']} and am carrying it to the {n['goal']}.")
        if ego_box is not None:
            return self._reply("nav_to_point", ego_box,
                               f"I see the {n['goal']} but it is out of reach; I move closer.",
                               f"I picked up the {n['obj']} and am getting closer to the {n['goal']}.")
        return self._reply("search_scene_frame", k,
                           f"I hold the {n['obj']} and must find the {n['goal']}; Image-{k} shows it.",
                           f"I picked up the {n['obj']} and am looking for the {n['goal']}.")

    @staticmethod
    def _last_failed(status, action: str) -> bool:
        """The previous action was `action` and failed (then re-approach instead of repeating)."""
        last = status.outcome
        return last is not None and last.action == action and last.failed

    def _spot_or_furniture_box(self, frame, furniture_name):
        label = int(self._plant.GetBodyByName(furniture_name).index())
        r = label_box(frame.label, label)
        if r is None:
            return (450, 450, 550, 550)
        (u1, v1, u2, v2), _ = r
        return pixels_to_box(u1, v1, u2, v2, self._K.width, self._K.height)

    @staticmethod
    def _reply(action, info, reasoning, summary) -> str:
        if action == "search_scene_frame":
            ai = int(info)
        else:
            ai = "<box>[[" + ", ".join(str(int(v)) for v in info) + "]]</box>"
        return json.dumps({"reasoning": reasoning, "action": action, "action_information": ai,
                           "summarization": summary})
