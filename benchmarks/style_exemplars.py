"""AdaIN targets from aligned exemplars against today's rule, on the validation split, by the panel.

    python benchmarks/style_exemplars.py [--checkpoint CKPT] [--rules ...] [--strength 1] [--split validation]

The training files proper are halved in each (style, action) cell (``exemplars.split_files``): one
half is the exemplar bank, the other trains the panel's judges, so no judge has seen an exemplar.
Every rule styles the same transfers as ``evaluate`` (each content x each style, the style from a
clip of another content, foot lock on), scored by ``style_bands.score``. Rules:

  product           what ``msxfer transfer`` does with this bank in the checkpoint
  part-legs         the product's target on the legs only (the whole-clip rule's on the rest); part-upper: the
                    rest of the body only
  checkpoint        the whole-clip rule (whole-clip statistics, style offsets)
  nf-checkpoint     the whole-clip rule with no flow (the baseline)
  nf-product        the product's rule with no flow: its bank of the same files, read as input features
  ex-sS-kK          exemplars: the style clip's estimated style, the content's estimated action, the K
                    best-aligned exemplars' moving statistics over S latent frames (``exemplars``)
  ex-sS-kK-true     the same with the true labels (the style clip's style, the content's action)
  exr-sS-kK         the exemplars' smoothed latents outright (replacement) instead of their statistics
  ex...-lat         aligned on the latents instead of root-local poses
  ex...-pre         the exemplars aligned only among the ``exemplars.PRESELECT`` of nearest mean pose
  ex...-mixB        B of the exemplars' latent and 1 - B of the whole-clip rule's
  ex...-feetW        the feet's and toes' positions weighted W in the alignment
  ex...-own         the style clip itself joins the exemplars when its estimated action is the content's
  ...-twist         a diagnostic after any rule (product-twist, ceiling-twist): each output joint's mean turn
                    about its own bone over the clip, which no joint position shows, set back to the content's
                    (``twist_means_of``): how much of a rule's style lies where no position tells it
  ceiling           the evaluation's ceiling row (``evaluation.ceiling``): another clip of the split of the
                    target style and the content's action, on the content's timing, path and steps; over
                    the (content, style) pairs that have one, own styles included
"""
from __future__ import annotations

import time
import warnings
from dataclasses import replace

import numpy as np
import torch

from common import parser, single_thread, split_and_checkpoint, style_pairs, training_reader
from common import panel as build_panel
from msxfer import exemplars as EX
from msxfer import pipeline as TR
from msxfer import rotations as rot
from msxfer.bvh import read_bvh
from msxfer.motion import Motion, forward_kinematics
from msxfer.rig.motion_frames import world_frames
from msxfer.rig.roles import find_roles
from msxfer.evaluation import ceiling
from msxfer.evaluation.baseline import no_flow_checkpoint
from msxfer.style_offsets import stat_vector
import style_bands
from style_bands import finish_outputs, latent, run_rule, score


def bank_of(ck, items):
    out = []
    held = set(ck.extra.get("holdout_styles", []))
    for it in items:
        if it.style in held:
            continue
        try:
            p, z = latent(ck, read_bvh(it.path), it.path.name)
        except TR.TransferError:
            continue
        out.append(EX.Exemplar(it.style, it.content, it.path.name, z.double().numpy(),
                               EX.pose_features(p.resampled)))
    return EX.ExemplarBank(out)


def action_of(ck, z):
    mean, std = TR.style_stats(z[None])
    f = stat_vector(mean[0, :, 0].double().numpy(), std[0, :, 0].double().numpy())
    return ck.style_map.actions[int(np.argmax(ck.style_map.action_probabilities(f)))]


def run_exemplars(rule, ck, bank, clips, pick, styles, strength):
    parts = rule.split("-")
    sigma = float(next(p[1:] for p in parts if p.startswith("s") and p[1:].replace(".", "").isdigit()))
    top = int(next(p[1:] for p in parts if p.startswith("k") and p[1:].isdigit()))
    true, on_latent, replace_z, own = "true" in parts, "lat" in parts, parts[0] == "exr", "own" in parts
    mix = float(next((p[3:] for p in parts if p.startswith("mix")), 1.0))
    feet = float(next((p[4:] for p in parts if p.startswith("feet")), 1.0))
    wcol = foot_weights(ck.skeleton, feet)
    prepared = [latent(ck, c.motion, c.name) for c in clips]
    stats = [TR.style_from_motions([(c.motion, c.name)], ck) for c in clips]
    names = list(ck.style_map.classes)
    feats = [(z.double().numpy(), z.double().numpy().T if on_latent else EX.pose_features(p.resampled))
             for p, z in prepared]
    actions = [c.content if true else action_of(ck, z) for c, (_, z) in zip(clips, prepared)]
    outs, rows, fallback = [], [], 0
    for i, c in enumerate(clips):
        p, z = prepared[i]
        zn, pc = feats[i]
        zs = []
        for s in styles:
            j = pick[(i, s)]
            st = stats[j]
            style = clips[j].style if true else names[int(np.argmax(st.weights))]
            cands = bank.of(style, actions[i])
            if "pre" in parts:
                cands = EX.nearest(cands, pc)
            if feet != 1.0:
                cands = [replace(e, poses=e.poses * wcol) for e in cands]
            if on_latent:
                cands = [replace(e, poses=e.z.T) for e in cands]
            if own and actions[j] == actions[i]:
                cands = cands + [EX.Exemplar(style, actions[j], clips[j].name, feats[j][0], feats[j][1])]
            if not cands:
                fallback += 1
                mean_t, std_t = TR.target_stats(z[None], st, ck)
                zs.append(TR.adain(z[None], mean_t, std_t, strength)[0])
                continue
            mean_t, std_t = EX.target_frames(zn, pc if on_latent else pc * wcol, cands, top, sigma)
            if replace_z:
                zz = strength * mean_t + (1 - strength) * zn
            else:
                zz = EX.local_adain(zn, mean_t, std_t, strength, sigma)
            if mix < 1.0:
                whole = TR.adain(z[None], *TR.target_stats(z[None], st, ck), strength)[0].double().numpy()
                zz = mix * zz + (1 - mix) * whole
            zs.append(torch.as_tensor(zz, dtype=z.dtype))
        finish_outputs(ck, p, c, zs, styles, outs, rows)
    print(f"   {rule}: {fallback} of {len(rows)} transfers fell back to the whole-clip rule", flush=True)
    return outs, rows


def run_product(ck, clips, pick, styles, strength):
    """What ``msxfer transfer`` does with this bank in the checkpoint (``pipeline.stylize``)."""
    stats = [TR.style_from_motions([(c.motion, c.name)], ck) for c in clips]
    outs, rows = [], []
    for i, c in enumerate(clips):
        p = TR.prepare(c.motion, ck, c.name)
        for s in styles:
            d = TR.stylize([p], stats[pick[(i, s)]], ck, strength)[0]
            outs.append(TR.finish(p, d, ck, style_bands.FOOT_LOCK, check=False))
            rows.append((c, s))
    return outs, rows


def _mean_rotation(q: np.ndarray) -> np.ndarray:
    """The chordal mean of unit quaternions ``(T, 4)`` (signs aligned to the first)."""
    q = np.where(np.sum(q * q[:1], axis=-1, keepdims=True) < 0, -q, q)
    return rot.normalize(q.mean(0))


def twist_means_of(out: Motion, content: Motion, roles) -> Motion:
    """``out`` with each chain joint's mean turn about its own bone over the clip (its world rotation
    ``W`` against its motion frame ``Phi`` from joint positions: ``X = Phi^-1 W``) set to the content's,
    frame by frame ``W' = W K`` with ``K`` the twist about the joint's bone of ``mean(X_out)^-1 mean(X_c)``,
    which moves no joint that lies along that bone."""
    sk = out.skeleton
    w_o, p_o = forward_kinematics(out)
    w_c, p_c = forward_kinematics(content)
    f_o, f_c = world_frames(p_o, roles), world_frames(p_c, roles)
    new = w_o.copy()
    kids = {j: [k for k in range(sk.n_joints) if sk.parents[k] == j and np.linalg.norm(sk.offsets[k]) > 1e-9]
            for j in f_o}
    for j in f_o:
        if len(kids[j]) != 1:  # no bone of its own, or several children: positions fix its frame
            continue
        x_o = rot.multiply(rot.conjugate(rot.from_matrix(f_o[j])), w_o[:, j])
        x_c = rot.multiply(rot.conjugate(rot.from_matrix(f_c[j])), w_c[:, j])
        k = rot.multiply(rot.conjugate(_mean_rotation(x_o)), _mean_rotation(x_c))
        axis = sk.offsets[kids[j][0]] / np.linalg.norm(sk.offsets[kids[j][0]])
        twist = rot.normalize(np.concatenate([k[:1], (k[1:] @ axis) * axis]))
        new[:, j] = rot.multiply(w_o[:, j], twist)
    local = new.copy()
    for j in range(sk.n_joints):
        if sk.parents[j] >= 0:
            local[:, j] = rot.multiply(rot.conjugate(new[:, sk.parents[j]]), new[:, j])
    return out.copy(rotations=rot.normalize(local))


def foot_weights(sk, w: float) -> np.ndarray:
    """Per column of ``exemplars.pose_features`` its weight: ``w`` for the feet and toes, 1 elsewhere."""
    joints = [0] + [j for j in range(1, sk.n_joints) if np.linalg.norm(sk.offsets[j]) > 1e-9]
    per = np.array([w if any(k in sk.names[j].lower() for k in ("foot", "toe")) else 1.0 for j in joints])
    return np.repeat(per, 3).astype(np.float32)


def jerk_ratios(outs, rows) -> np.ndarray:
    """Each output's jerk over its content's (``evaluation.metrics.jerk``, world positions)."""
    from msxfer.evaluation.metrics import jerk
    from msxfer.motion import skeleton_height, world_positions

    out = []
    for o, (c, _) in zip(outs, rows):
        h = skeleton_height(c.motion.skeleton)
        out.append(jerk(world_positions(o), c.motion.fps, h) / jerk(world_positions(c.motion), c.motion.fps, h))
    return np.array(out)


LEG_WORDS = ("upleg", "leg", "foot", "toe", "hipjoint")


def run_parts(ck, clips, pick, styles, strength, part):
    """The product's aligned target on one part of the body only (``legs``: the hip joints, thighs,
    shins, feet and toes; ``upper``: the rest but the root), the whole-clip rule's elsewhere: the two
    decodings mixed joint by joint (4 feature channels each) before the change is applied."""
    names = [n.lower() for n in ck.skeleton.names]
    legs = np.array([any(w in n for w in LEG_WORDS) for n in names])
    pick_j = legs if part == "legs" else ~legs
    pick_j[0] = False
    chans = np.repeat(pick_j, 4)
    whole_ck = replace(ck, exemplars=None)
    stats = [TR.style_from_motions([(c.motion, c.name)], ck) for c in clips]
    outs, rows = [], []
    for i, c in enumerate(clips):
        p = TR.prepare(c.motion, ck, c.name)
        for s in styles:
            st = stats[pick[(i, s)]]
            aligned = TR.stylize([p], st, ck, strength)[0]
            whole = TR.stylize([p], st, whole_ck, strength)[0]
            d = whole.copy()
            d[chans] = aligned[chans]
            outs.append(TR.finish(p, d, ck, style_bands.FOOT_LOCK, check=False))
            rows.append((c, s))
    return outs, rows


def main() -> None:
    ap = parser(__doc__, data=True, checkpoint=True, split="validation")
    ap.add_argument("--rules", default="checkpoint,ex-s2-k3")
    ap.add_argument("--strength", type=float, default=1.0)
    ap.add_argument("--limit", type=int, default=0, help="every Nth content only (quick looks)")
    ap.add_argument("--by-action", action="store_true", help="the scores per action too")
    args = ap.parse_args()
    style_bands.BY_ACTION = args.by_action
    single_thread()
    warnings.simplefilter("ignore")
    t0 = time.time()
    split, ck = split_and_checkpoint(args.data, args.split, args.checkpoint)
    bank_items, judge_items = EX.split_files(split.train)
    judged = replace(split, train=judge_items)
    members = build_panel(judged, ck, training_reader(judged))
    bank = bank_of(ck, bank_items)
    clips = split.test[::args.limit] if args.limit else split.test
    pick, styles = style_pairs(clips, 0)
    print(f"{len(clips)} {args.split} contents x {len(styles)} styles at strength {args.strength:g}; bank "
          f"{len(bank.exemplars)} exemplars of {len(bank_items)} files ({bank.nbytes() / 1e6:.1f} MB as float16), "
          f"judges trained on the other {len(judge_items)} ({time.time() - t0:.0f} s)", flush=True)
    nf = {}
    for rule in args.rules.split(","):
        t1 = time.time()
        twist = rule.endswith("-twist")
        rule = rule[:-len("-twist")] if twist else rule
        if rule.startswith("nf-"):
            if "ck" not in nf:  # with the bank's files as its own bank (the same mechanism on the input features)
                held = set(ck.extra.get("holdout_contents", []))
                read = training_reader(split)
                kept = [(it, m) for it, m in zip(split.train, read()) if it.content not in held]
                nf["ck"] = no_flow_checkpoint(replace(ck, exemplars=bank), [it for it, _ in kept], [m for _, m in kept])
            if rule == "nf-product":
                outs, rows = run_product(nf["ck"], clips, pick, styles, args.strength)
            else:
                outs, rows = run_rule(rule[3:], replace(nf["ck"], exemplars=None), clips, split, None, pick, styles,
                                      args.strength)
        elif rule == "ceiling":
            todo = ceiling.pairs(clips)
            outs = [ceiling.oracle(clips[i].motion, clips[j].motion) for i, _, j in todo]
            rows = [(clips[i], st) for i, st, _ in todo]
        elif rule.startswith("part-"):
            outs, rows = run_parts(replace(ck, exemplars=bank), clips, pick, styles, args.strength, rule[5:])
        elif rule == "product":
            outs, rows = run_product(replace(ck, exemplars=bank), clips, pick, styles, args.strength)
        elif rule.startswith("ex"):
            outs, rows = run_exemplars(rule, ck, bank, clips, pick, styles, args.strength)
        else:
            outs, rows = run_rule(rule, ck, clips, split, None, pick, styles, args.strength)
        if twist:
            roles = find_roles(ck.skeleton)
            outs = [twist_means_of(o, c.motion, roles) for o, (c, _) in zip(outs, rows)]
            rule += "-twist"
        score(rule, members, outs, rows, styles, time.time() - t1, ck)
        print(f"   {rule}: jerk / the content's, median {np.median(jerk_ratios(outs, rows)):.2f}, "
              f"90th percentile {np.percentile(jerk_ratios(outs, rows), 90):.2f}", flush=True)


if __name__ == "__main__":
    main()
