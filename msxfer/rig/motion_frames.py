"""Bone frames read from the motion: each role joint's orientation from joint positions alone.

A BVH file stores rest offsets but no rest orientation, so how a joint's rotation reads (its axes,
its twist about the bone) is the exporter's choice. Joint positions are not: the same movement
written on any rig has the same positions. So each chain joint's *motion frame* is built per frame
from positions only: its bone's direction, and a second direction the body gives,

- thigh and shin: the knee's hinge (the normal of the hip-knee-ankle plane); upper arm and
  forearm: the elbow's; the foot: the ankle's (shin and foot);
- hips and spine: the line of the hips, turning into the line of the shoulders along the spine;
  neck: the shoulders' line; the bone from the pelvis to the thigh: the pelvis's up (toward the
  spine); the clavicles: the chest's up (toward the neck);
- the head, hands and toes, whose own turn no position shows: the frame of the bone before them,

and on a skeleton that lacks parts (``roles.Roles.missing``): no arms, the hips' line for the
shoulders'; no head or neck, the top of the torso for the head (``Roles.top``) and the spine for
the chest's up; an arm without a hand, no hinge (its upper arm read by the body's forward on both
sides of the fit, and its forearm, then an end, by the bone before it);

and a joint's frame in its own coordinates is the average over the clip of ``W^-1 Phi`` (its world
rotation's inverse times its motion frame), each frame weighted by how well its two directions
fix the frame (the squared sine of their angle; a straight knee says nothing of its hinge). That
average is one constant per joint, so the file keeps its own twist over time; and it is the same
for the same movement on any rig: another rig's joint axes turn ``W`` by a constant ``c``, and the
average by ``c^-1`` with it. A limb that never bends in the clip reads its frame from the body
axes instead (the hips' line for a leg, the torso's forward for an arm), on both sides of the fit.

The checkpoint's side is the same average over its training clips (``fit_checkpoint_frames``),
stored in the checkpoint; the fit turns each file's frames onto it (``fit.fit_rig``), and
``preprocess`` reads the training clips through that same fit, so training and transfer read alike.

The per-frame reading (``preprocess --reading frames``, a ``PerFrame`` checkpoint) has no constant
per clip for the body: the model reads each checkpoint joint's world rotation as ``Phi(t) Fc^-1``,
``Phi(t)`` the file joint's motion frame on that frame (``world_frames``) and ``Fc`` the checkpoint's
average of ``W^-1 Phi`` over its training frames (``Rig.reads``). It differs from the reading above
where the per-clip one reads the bone of a joint that turns on its own: the pelvis is read from the
hips and the thighs' roots (Xia's hips, pelvis bones and lower back all start at one place, so the
hips' next joint lies along the lower back's bone), a torso joint whose next joint hangs from a joint
at its place (Xia's chest, under its neck) by the bone before it, and a limb's hinge has the limb's
natural bend added (``_natural_bend``), so a straight knee or elbow reads smoothly, with no switch
to the body reading. The ends (head, hands, toes), whose own turn no position shows, keep it: each
is read by its local rotation under its parent's reading and one constant per clip, the average of
``W^-1 Phi`` with ``Phi`` the bone before it, as above; read instead as rigid on that bone, the
model could not move them, and the rotation judge of the validation panel fell from 41.9% to 27.6%
(content kept 94.0% to 81.2%). The model's change goes back as a world change on the file's own
rotations (``Rig.back``), so the file keeps its own axes and twist.

The per-frame reading reads every foot, with a toe after it or without, by where its toe would be
(``_virtual_toe``: a direction fixed in the foot, found once per clip from the knee's hinge and the
shin, turned by the foot's own rotation), and the leg's hinge with it, so that a skeleton without toes
reads its legs as one with them. Retrained so, the validation panel read the same worst judge (35.7%),
2.3 points more contents and 3.4 points less on the rotation judge than reading the real toe. On a
skeleton that lacks other parts it reads what the positions still show: a torso without arms by the
hips' line for the shoulders'; an arm without a hand, whose hinge no position shows, by its own
rotation with the clip's mean set to the training mean (``fit._unread_by_the_training_mean``).
"""
from __future__ import annotations

import numpy as np

from .. import rotations as rot
from ..motion import Motion
from .frames import limb_order
from .roles import CHAINS, SIDES, Roles
from .world import sampled_frames, sampled_kinematics

HINGE, BODY = 0, 1  # the two readings of a limb joint: by its hinge, or by the body's axes
MIN_HINGE = 0.02  # a limb's mean squared sine of its bend below this: its hinge is not told
MAX_FRAMES = 256  # frames read, evenly spread over the clip
_HINGED = ("upper_arm", "forearm", "upper_leg", "lower_leg")


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _weighted_frames(primary: np.ndarray, secondary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation matrices ``(T, 3, 3)`` (columns: primary, secondary made orthogonal, their cross)
    and weights ``(T,)``: the squared length of the secondary's part across the primary (a unit
    body axis: the squared sine of its angle with the bone; a hinge: the squared sine of the bend)."""
    e1 = _unit(primary)
    e2 = secondary - np.sum(secondary * e1, axis=-1, keepdims=True) * e1
    w = np.sum(e2 * e2, axis=-1)
    e2 = _unit(e2)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1), w


# the weight of the spine's direction in the pelvis's up of the per-frame reading, beside the hips'
# height over the thighs' roots in hip widths (Xia: 0.7), which is left undefined where the hips sit
# on the line of the thighs' roots
PELVIS_SPINE = 0.1


class _Shape:
    """What the per-frame reading takes from a clip as a whole, read on some of its frames (joint
    positions ``pos (N, J, 3)`` and world rotations ``world (N, J, 4)``, None without them): which
    joints stand apart from each other, and the direction in which each foot's toe would be, in the
    foot's coordinates (``_virtual_toe``). Read on the frames the clip's constants are averaged over, so a
    clip read whole and one read a block of frames at a time read alike."""

    def __init__(self, roles: Roles, pos: np.ndarray, world: np.ndarray | None = None):
        self.roles, self.pos, self.world = roles, pos, world
        self.tiny = 1e-6 * (float(np.ptp(pos.reshape(-1, 3), axis=0).max()) if pos.size else 1.0)
        self.after = limb_order(roles)
        self._next: dict[int, int | None] = {}
        self._apart: dict[tuple[int, int], bool] = {}
        self._toes: dict[int, np.ndarray | None] = {}
        self.own: set[int] = set()  # the joints read by a frame of their own, not the one before them (``per_frame_clip``)
        self._body: _Body | None = None

    def apart(self, a: int, b: int) -> bool:
        """Whether joints ``a`` and ``b`` are ever apart (kept: asked for most joints several times)."""
        if (a, b) not in self._apart:
            self._apart[a, b] = bool(np.any(np.linalg.norm(self.pos[:, a] - self.pos[:, b], axis=-1) > self.tiny))
        return self._apart[a, b]

    def next_along(self, j: int) -> int | None:
        """The first joint after ``j`` along its limb that is not at its place, or None."""
        if j not in self._next:
            self._next[j] = next((k for k in self.after[j] if self.apart(k, j)), None)
        return self._next[j]

    def toe(self, foot: int) -> np.ndarray | None:
        """``(3,)``: the direction of where a foot's toe would be, in the foot's coordinates, or None."""
        if foot not in self._toes:
            if self.world is not None and self._body is None:
                self._body = _Body(self.roles, self.pos, self.world, self)  # one for both feet
            self._toes[foot] = None if self.world is None else _virtual_toe(self.roles, self._body, foot)
        return self._toes[foot]


class _Body:
    """Per-frame directions of one clip (or a block of its frames): joint positions ``pos (T, J, 3)``
    and the body's lines; ``shape`` the clip's (``_Shape``), by default read on these frames."""

    def __init__(self, roles: Roles, pos: np.ndarray, world: np.ndarray | None = None, shape: _Shape | None = None):
        j = roles.joints
        self.pos = pos
        self.world = world  # world rotations (T, J, 4), for where the feet's toes would be (``toe_of``)
        self.shape = _Shape(roles, pos, world) if shape is None else shape
        self.tiny = self.shape.tiny
        self._toes: dict[int, np.ndarray | None] = {}
        self.hips_line = _unit(pos[:, j["left_upper_leg"]] - pos[:, j["right_upper_leg"]])
        arms = all(f"{s}_upper_arm" in j for s in SIDES)  # else the hips' line stands in for the shoulders'
        self.shoulders = _unit(pos[:, j["left_upper_arm"]] - pos[:, j["right_upper_arm"]]) if arms else self.hips_line
        self.hips = pos[:, j["hips"]]
        self.spine = pos[:, j["chest"]] - self.hips
        self.up = _unit(pos[:, roles.top()] - self.hips)  # the head, or the top of the torso
        self.forward = _unit(np.cross(self.hips_line + self.shoulders, self.up))
        self.pelvis_up = self.toward_next(j["hips"])  # fixed in the pelvis
        thighs = pos[:, j["left_upper_leg"]], pos[:, j["right_upper_leg"]]
        width = np.maximum(np.linalg.norm(thighs[0] - thighs[1], axis=-1, keepdims=True), self.tiny)
        # the pelvis's own up, from the triangle of the hips and the thighs' roots (``PELVIS_SPINE``)
        self.pelvis_own_up = (self.hips - 0.5 * (thighs[0] + thighs[1])) / width + PELVIS_SPINE * self.pelvis_up
        self.chest_up = self.toward_next(j["chest"])  # fixed in the chest

    def next_along(self, j: int) -> int | None:
        """The first joint after ``j`` along its limb that is not at its place in the clip, or None."""
        return self.shape.next_along(j)

    def toe_of(self, roles: Roles, foot: int) -> np.ndarray | None:
        """Unit directions ``(T, 3)`` toward where a foot's toe would be (``_virtual_toe``), or None."""
        if foot not in self._toes:
            d = self.shape.toe(foot)
            self._toes[foot] = None if d is None or self.world is None else \
                rot.rotate(self.world[:, foot], np.broadcast_to(d, (len(self.pos), 3)))
        return self._toes[foot]

    def own_bone(self, j: int, parents: np.ndarray) -> np.ndarray:
        """Unit directions ``(T, 3)`` of torso joint ``j``'s own bone for the per-frame reading: to
        the next joint along the torso where that is its child; where a joint at ``j``'s place
        with a rotation of its own comes between (Xia's neck and clavicles start at the chest, so
        the chest's next joint lies along the neck's bone, which the neck turns), the bone before
        it, from its parent; the torso's up where neither is."""
        nxt, p = self.next_along(j), int(parents[j])
        if nxt is not None and int(parents[nxt]) == j:
            return self.toward(j, nxt)
        if p >= 0 and self.shape.apart(j, p):
            return self.toward(p, j)
        return self.toward_next(j)

    def toward(self, a: int, b: int) -> np.ndarray:
        """Unit directions ``(T, 3)`` from joint ``a`` to joint ``b``."""
        return _unit(self.pos[:, b] - self.pos[:, a])

    def toward_next(self, j: int) -> np.ndarray:
        """Unit directions ``(T, 3)`` from torso joint ``j`` to the next one along the torso that is
        not at its place; the torso's up where none is (a chest with no neck or head above it)."""
        nxt = self.next_along(j)
        return self.up if nxt is None else self.toward(j, nxt)

    def torso_line(self, j: int) -> np.ndarray:
        """The left-right line at joint ``j`` of the spine: the hips' line, turning into the
        shoulders' as ``j`` rises from the hips to the chest."""
        h = np.sum((self.pos[:, j] - self.hips) * self.spine, axis=-1) / np.maximum(
            np.sum(self.spine * self.spine, axis=-1), 1e-12)
        a = np.clip(h, 0.0, 1.0)[:, None]
        return (1.0 - a) * self.hips_line + a * self.shoulders


def _limb_joint(roles: Roles, side: str, role: str) -> int:
    return roles.joints[f"{side}_{role}"]


def _hinged(roles: Roles, side: str, roles_of_limb: tuple[str, str, str]) -> bool:
    """Whether the limb has the three joints that fix its hinge (an arm without a hand has not)."""
    return all(f"{side}_{r}" in roles.joints for r in roles_of_limb)


def _directions(roles: Roles, body: _Body, per_frame: bool = False) -> dict[int, list[tuple[np.ndarray, np.ndarray]]]:
    """Per chain joint its (primary, secondary) per-frame directions ``(T, 3)``: ``[hinge, body]``
    for the hinged limb joints, ``[body]`` for the others. End joints (head, hands, toes, and any
    joint whose limb goes no further) are left out: they take the frame before them. ``per_frame``:
    one reading for the hinged limb joints too, the hinge with the limb's natural bend added
    (``natural_hinge``), which stays defined where the limb is straight."""
    out = {}
    hinge_of = {}
    parents = roles.skeleton.parents
    chest_up = body.own_bone(roles.joints["chest"], parents) if per_frame else body.chest_up
    for s in SIDES:
        for a, b, c, names in (("upper_arm", "forearm", "hand", ("upper_arm", "forearm")),
                               ("upper_leg", "lower_leg", "foot", ("upper_leg", "lower_leg"))):
            if not _hinged(roles, s, (a, b, c)):
                continue
            ja, jb, jc = (_limb_joint(roles, s, r) for r in (a, b, c))
            upper, lower = body.toward(ja, jb), body.toward(jb, jc)
            h = np.cross(upper, lower)
            if per_frame:
                h = h + _natural_bend(roles, body, s, a, upper, lower, jc)
            for n in names:
                hinge_of[f"{s}_{n}"] = h
    for chain, _, _, _ in CHAINS:
        for j in roles.chains[chain]:
            nxt = body.next_along(j)
            toe = body.toe_of(roles, j) if per_frame and chain.endswith("_foot") else None
            if toe is not None:
                shin = body.toward(_limb_joint(roles, chain.split("_")[0], "lower_leg"), j)
                out[j] = [(toe, np.cross(shin, toe))]
                continue
            if nxt is None or chain in ("head",) or chain.endswith(("_hand", "_toe")):
                continue
            primary = body.own_bone(j, parents) if per_frame and chain in ("spine", "neck") else body.toward(j, nxt)
            if chain in hinge_of and per_frame:
                out[j] = [(primary, hinge_of[chain])]
            elif chain in hinge_of:
                side_body = body.forward if "arm" in chain else body.hips_line
                out[j] = [(primary, hinge_of[chain]), (primary, side_body)]
            elif chain.endswith(_HINGED) and per_frame:  # no hinge to read: the joint before it (the
                continue  # per-frame fit reads it by its own rotation, ``fit._unread_by_the_training_mean``)
            elif chain.endswith(_HINGED):  # a limb with no hinge to read (an arm without a hand)
                out[j] = [(primary, body.forward if "arm" in chain else body.hips_line)]
            elif chain.endswith("_foot"):
                shin = body.toward(_limb_joint(roles, chain.split("_")[0], "lower_leg"), j)
                out[j] = [(primary, np.cross(shin, primary))]
            elif chain == "hips" and per_frame:  # the pelvis itself, not the first bone of the spine
                out[j] = [(body.hips_line, body.pelvis_own_up)]
            elif chain in ("hips", "spine"):
                out[j] = [(primary, body.torso_line(j))]
            elif chain == "neck":
                out[j] = [(primary, body.shoulders)]
            elif chain.endswith("_pelvis"):  # the bone from the pelvis to the thigh
                out[j] = [(primary, body.pelvis_own_up if per_frame else body.pelvis_up)]
            else:  # the clavicles
                out[j] = [(primary, chest_up)]
    return out


ARM_BEND = 0.15  # the weight of an arm's natural bend in its per-frame hinge: the sine of 8.6 degrees of bend
ANKLE = 1.0  # the weight of the ankle's hinge in a leg's per-frame hinge


def _natural_bend(roles: Roles, body: _Body, side: str, upper_role: str, upper: np.ndarray, lower: np.ndarray,
                  end: int) -> np.ndarray:
    """What the per-frame reading adds to a limb's hinge (the cross product of its two bones, as
    long as the sine of the bend) so that a straight limb does not leave it undefined: for a leg,
    ``ANKLE`` times the ankle's hinge (the toe's direction, ``_Body.toe_of``, cross the shin's: a knee
    and an ankle bend about nearly one axis, 3-8 degrees apart, median, on Xia clips where the
    knee bends over 25 degrees, while a nearly straight knee's own hinge swings by up to 150
    degrees, the knee overstretched by a few degrees in the data); without the foot's world
    rotation, and for an arm, ``ARM_BEND`` times the hinge of its natural bend, ``upper x bend``
    (the body's forward for an arm, its backward for a leg). A bent limb reads mostly its own
    hinge, a straight one its natural bend, and the reading turns smoothly from one to the other
    (no switch)."""
    if upper_role == "upper_leg":
        toe = body.toe_of(roles, end)
        if toe is not None:
            return ANKLE * np.cross(toe, lower)
        return ARM_BEND * np.cross(upper, -body.forward)
    return ARM_BEND * np.cross(upper, body.forward)


FOOT_ANGLE = np.radians(102.0)  # a foot's mean angle to the line up its shin (the Xia training clips': 88-118, p10-p90)


def _virtual_toe(roles: Roles, body: _Body, foot: int) -> np.ndarray | None:
    """For a foot, the direction ``(3,)`` in the foot's coordinates in which its toe would lie, read
    the same whether the file has the toe or not; the foot's own world rotation turns it on every
    frame (``_Body.toe_of``). It is square to the ankle's hinge, taken as the clip's knee hinge in the
    foot's coordinates (averaged over the frames weighted by how much the knee bends: a knee and an
    ankle bend about nearly one axis, 1 - cos 10 degrees apart on average on Xia clips), and at
    ``FOOT_ANGLE`` to the clip's mean line up the shin, toward the side where the ankle bends as the
    knee does; a clip whose knee hardly bends takes the hips' line for the hinge. ``W`` turns with the
    file's axes and the direction against it, so the reading is the same on any rig; the clip's own
    mean ankle angle is not kept. None without world rotations."""
    if body.world is None:
        return None
    side = next(s for s in SIDES if roles.joints.get(f"{s}_foot") == foot)
    hip, knee = (roles.joints[f"{side}_{r}"] for r in ("upper_leg", "lower_leg"))
    thigh, shin = body.toward(hip, knee), body.toward(knee, foot)
    bend = np.cross(thigh, shin)  # (T, 3), as long as the sine of the bend
    w = np.sum(bend * bend, axis=-1)
    inv = rot.conjugate(body.world[:, foot])
    # each frame's knee hinge weighted by the squared sine of the bend, and the hips' line (a straight
    # knee's natural hinge, along the bent knee's to cos 14 degrees on average on Xia clips) by MIN_HINGE
    hinge = rot.rotate(inv, bend * np.sqrt(w)[:, None] + MIN_HINGE * body.hips_line)  # in the foot's coordinates
    axis = _unit(np.sum(hinge, axis=0))
    up = np.sum(rot.rotate(inv, -shin), axis=0)
    up = _unit(up - np.dot(up, axis) * axis)
    across = np.cross(axis, up)
    shin_f = rot.rotate(inv, shin)
    for sign in (1.0, -1.0):
        d = np.cos(FOOT_ANGLE) * up + sign * np.sin(FOOT_ANGLE) * across
        if np.sum(np.cross(np.broadcast_to(d, shin_f.shape), shin_f) * hinge) > 0:  # the ankle's hinge along the knee's
            return d
    return d


def world_frames(pos: np.ndarray, roles: Roles, world: np.ndarray | None = None,
                 shape: _Shape | None = None) -> dict[int, np.ndarray]:
    """The per-frame reading: per chain joint its motion frame in world coordinates on every frame,
    rotation matrices ``(T, 3, 3)``, from joint positions ``pos (T, J, 3)`` alone (``_directions``
    with ``per_frame``); an end joint (head, hands, toes) takes the frame of the joint before it,
    since no position shows its own turn. A foot without a toe also reads its own world rotation
    (``world (T, J, 4)``). ``shape``: the clip's (``clip_shape``) when these are some of its frames."""
    return {j: phi for j, (phi, _) in _per_frame(roles, _Body(roles, pos, world, shape)).items()}


def clip_shape(motion: Motion, roles: Roles) -> _Shape:
    """The ``_Shape`` of ``motion``, read on the frames its constants are averaged over."""
    return _Shape(roles, *reversed(sampled_kinematics(motion, MAX_FRAMES)))


def _per_frame(roles: Roles, body: _Body) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per chain joint ``(frames (T, 3, 3), weights (T,))`` of the per-frame reading (``world_frames``)."""
    dirs = _directions(roles, body, per_frame=True)
    read = list(dirs)
    if read:  # every joint's frames in one pass, (T, n, ...)
        frames, weights = _weighted_frames(np.stack([dirs[j][0][0] for j in read], axis=1),
                                           np.stack([dirs[j][0][1] for j in read], axis=1))
        built = {j: (frames[:, k], weights[:, k]) for k, j in enumerate(read)}
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for chain, _, _, _ in CHAINS:
        for j in roles.chains[chain]:
            if j in dirs:
                out[j] = built[j]
            elif int(roles.skeleton.parents[j]) in out:
                out[j] = out[int(roles.skeleton.parents[j])]
    return out


class PerFrame(dict):
    """A checkpoint's motion frames of the per-frame reading (``world_frames``): joint -> ``(2, 4)``,
    the same frame twice. A file is then read by its motion frames on every frame, not by one
    constant per clip (``fit.fit_rig``)."""


def clip_frames(motion: Motion, roles: Roles, per_frame: bool = False) -> tuple[dict[int, np.ndarray], np.ndarray]:
    """Per chain joint of ``motion`` its motion frame in its own joint coordinates, ``(2, 4)``:
    the hinge reading and the body reading (the same for joints with one reading, and for all
    with ``per_frame``), and per limb chain joint whether the clip tells its hinge (``(J,)``
    bool, True for the others)."""
    return frames_of(*sampled_kinematics(motion, MAX_FRAMES), roles, per_frame)


WHOLE = 4096  # frames up to which a clip's per-frame reading is kept whole for ``Rig.reads`` (``mapping.KEEP``)


def per_frame_clip(motion: Motion, roles: Roles) -> tuple[dict[int, np.ndarray], np.ndarray, tuple]:
    """``clip_frames(motion, roles, per_frame=True)``, and what the per-frame reading of the whole clip
    needs (``Rig.reads``): ``(world rotations (T, J, 4), joint -> world frames (T, 3, 3), the clip's
    _Shape)``. The clip's constants are averaged over the frames ``clip_frames`` reads (``MAX_FRAMES``,
    spread evenly), as the training clips' were. A clip of up to ``WHOLE`` frames is read on every
    frame once, here; a longer one only on those frames (the first two entries None), and
    ``Rig.reads`` reads it a block of frames at a time, which reads each frame alike."""
    from ..motion import forward_kinematics

    frames = sampled_frames(motion.n_frames, MAX_FRAMES)
    whole = motion.n_frames <= WHOLE
    if whole:
        world, pos = forward_kinematics(motion)
        shape = _Shape(roles, pos[frames], world[frames])
        readings = _per_frame(roles, _Body(roles, pos, world, shape))
        wm = rot.to_matrix(world[frames])
        picked = {j: (phi[frames], w[frames]) for j, (phi, w) in readings.items()}
    else:
        world, pos = sampled_kinematics(motion, MAX_FRAMES)
        shape = _Shape(roles, pos, world)
        readings = picked = _per_frame(roles, _Body(roles, pos, world, shape))
        wm = rot.to_matrix(world)
    parents = roles.skeleton.parents
    shape.own = {j for j, r in readings.items() if readings.get(int(parents[j])) is not r}
    sums = {}
    for j, (phi, w) in picked.items():
        m = _weighted_sum(wm[:, j], phi, w)
        sums[j] = (np.stack([m, m]), np.array([w.sum()] * 2))
    mine = _polar_each({j: ms for j, (ms, _) in sums.items()})
    phis = {j: phi for j, (phi, _) in readings.items()} if whole else None
    return mine, _told(sums, roles, len(frames)), (world if whole else None, phis, shape)


def frames_of(world: np.ndarray, pos: np.ndarray, roles: Roles, per_frame: bool = False
              ) -> tuple[dict[int, np.ndarray], np.ndarray]:
    """``clip_frames`` from world rotations ``(T, J, 4)`` and positions ``(T, J, 3)``."""
    sums = frame_sums(world, pos, roles, per_frame)
    return _polar_each({j: ms for j, (ms, _) in sums.items()}), _told(sums, roles, len(world))


def frame_sums(world: np.ndarray, pos: np.ndarray, roles: Roles, per_frame: bool = False
               ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per chain joint the weighted sums ``(2, 3, 3)`` of ``W^-1 Phi`` (hinge, body readings)
    and the sums of their weights ``(2,)``: what ``frames_of`` averages, summed so that many clips
    (a training set) can be added up. End joints take the sums of the joint before them in
    their own coordinates. ``per_frame``: of the per-frame reading (``world_frames``), twice."""
    body = _Body(roles, pos)
    dirs = _directions(roles, body, per_frame)
    wm = rot.to_matrix(world)  # (T, J, 3, 3)
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    phis: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chain, _, _, _ in CHAINS:
        for j in roles.chains[chain]:
            readings = dirs.get(j)
            if readings is None:  # an end joint: the frames of the joint before it along its limb
                before = int(roles.skeleton.parents[j])
                readings_phi = phis.get(before)
                if readings_phi is None:
                    continue
            else:
                readings_phi = [_weighted_frames(p, s) for p, s in readings]
                if len(readings_phi) == 1:
                    readings_phi = readings_phi * 2
            phis[j] = readings_phi
            ms = np.stack([_weighted_sum(wm[:, j], phi, w) for phi, w in readings_phi])
            out[j] = (ms, np.array([w.sum() for _, w in readings_phi]))
    return out


def _weighted_sum(w_mat: np.ndarray, phi: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``(3, 3)``: the sum over frames of ``weights * W^T Phi`` (``W``, ``Phi (T, 3, 3)``), one product."""
    a = w_mat.reshape(-1, 3)  # (3T, 3)
    return (a * np.repeat(weights, 3)[:, None]).T @ phi.reshape(-1, 3)


def _polar(m: np.ndarray) -> np.ndarray:
    """The rotations ``(..., 4)`` nearest summed frames ``m (..., 3, 3)`` (``frame_sums``): their
    orthogonal polar factors, all in one decomposition."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= np.where(d == 0, 1.0, d)[..., None]
    return rot.from_matrix(u @ vt)


def _polar_each(sums: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    """``_polar`` of every joint's summed frames ``(2, 3, 3)``, joint -> ``(2, 4)``."""
    if not sums:
        return {}
    joints = list(sums)
    q = _polar(np.stack([sums[j] for j in joints]))
    return {j: q[k] for k, j in enumerate(joints)}


def _told(sums: dict, roles: Roles, n: int) -> np.ndarray:
    """``(J,)`` bool: False for the limb chain joints whose limb the clip does not bend enough to
    tell its hinge (mean weight below ``MIN_HINGE``), or that has no hinge to tell (an arm without
    a hand), True for every other joint."""
    told = np.ones(roles.skeleton.n_joints, dtype=bool)
    for s in SIDES:
        for limb, hinge in ((("upper_arm", "forearm", "hand"), ("upper_arm", "forearm", "hand")),
                            (("upper_leg", "lower_leg"), ("upper_leg", "lower_leg", "foot"))):
            if f"{s}_{limb[0]}" not in roles.joints:
                continue
            j = roles.joints[f"{s}_{limb[0]}"]
            ok = _hinged(roles, s, hinge) and j in sums and sums[j][1][HINGE] >= MIN_HINGE * max(n, 1)
            for r in limb:
                told[list(roles.chains[f"{s}_{r}"])] = ok
    return told


def fit_checkpoint_frames(motions: list[Motion], roles: Roles, per_frame: bool = False) -> dict[int, np.ndarray]:
    """The checkpoint's side: per chain joint its motion frame ``(2, 4)`` (hinge and body readings)
    averaged over all of ``motions`` (its training clips, on its own skeleton), each clip read as
    ``clip_frames`` reads one; ``per_frame``: the average of ``W^-1 Phi`` of the per-frame reading
    (``world_frames``) over every frame read, a ``PerFrame``."""
    total: dict[int, np.ndarray] = {}
    for m in motions:
        for j, (ms, _) in frame_sums(*sampled_kinematics(m, MAX_FRAMES), roles, per_frame).items():
            total[j] = total[j] + ms if j in total else ms
    out = _polar_each(total)
    return PerFrame(out) if per_frame else out


def frames_to_payload(frames: dict[int, np.ndarray] | None) -> dict | None:
    """Motion frames as plain lists (a checkpoint's, or a dataset's meta)."""
    if frames is None:
        return None
    out = {"joints": [int(j) for j in sorted(frames)], "frames": [np.asarray(frames[j]).tolist() for j in sorted(frames)]}
    return out | ({"reading": "per frame"} if isinstance(frames, PerFrame) else {})


def frames_from_payload(p: dict | None) -> dict[int, np.ndarray] | None:
    if p is None:
        return None
    out = {int(j): np.asarray(f, dtype=np.float64).reshape(2, 4) for j, f in zip(p["joints"], p["frames"])}
    if not all(np.all(np.isfinite(f)) for f in out.values()):
        raise ValueError("non-finite motion frames")
    reading = p.get("reading", "per clip")
    if reading not in ("per clip", "per frame"):
        raise ValueError(f"unknown motion frame reading {reading!r}")
    return PerFrame(out) if reading == "per frame" else out
