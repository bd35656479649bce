"""The per-frame reading of motion frames (``rig.motion_frames.world_frames``): continuous where a
limb straightens, and kept as such in the dataset's and the checkpoint's payload."""
from __future__ import annotations

import numpy as np

from msxfer.rig.motion_frames import PerFrame, _natural_bend, frames_from_payload, frames_to_payload


class _Leg:
    """The few directions ``_natural_bend`` reads of a body, for one leg: where its toe would be."""

    forward = np.array([[0.0, 0.0, 1.0]])

    def __init__(self, foot: np.ndarray):
        self.foot = foot

    def toe_of(self, roles, foot):
        return self.foot


def test_a_knee_that_straightens_and_overstretches_reads_a_continuous_hinge():
    """From 40 degrees of bend through straight to 5 degrees overstretched, the hinge the reading
    gives the thigh turns by little and never jumps, where the bones' own cross product flips."""
    thigh = np.array([[0.0, -1.0, 0.0]])
    foot = np.array([[0.0, 0.0, 1.0]])
    hinges = []
    for bend in np.radians(np.linspace(40.0, -5.0, 46)):
        shin = np.array([[0.0, -np.cos(bend), -np.sin(bend)]])
        h = np.cross(thigh, shin) + _natural_bend(None, _Leg(foot), "left", "upper_leg", thigh, shin, 0)
        hinges.append(h[0] / np.linalg.norm(h[0]))
    hinges = np.array(hinges)
    steps = np.degrees(np.arccos(np.clip(np.sum(hinges[1:] * hinges[:-1], axis=-1), -1, 1)))
    assert steps.max() < 1.0 and np.allclose(hinges, [1.0, 0.0, 0.0], atol=1e-9)
    own = np.array([np.cross(thigh[0], [0.0, -np.cos(b), -np.sin(b)]) for b in np.radians([5.0, -5.0])])
    assert np.dot(own[0], own[1]) < 0  # the bones alone flip their hinge as the knee overstretches


def test_the_per_frame_reading_survives_its_payload():
    q = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    back = frames_from_payload(frames_to_payload(PerFrame({3: q})))
    assert isinstance(back, PerFrame) and np.array_equal(back[3], q)
    assert not isinstance(frames_from_payload(frames_to_payload({3: q})), PerFrame)
