"""Which statistics AdaIN should swap, chosen on the validation split and scored by the whole panel.

    python benchmarks/style_bands.py [--checkpoint CKPT] [--data ../shared/data/xia] [--rules ...]
                                     [--strength 1] [--split validation]

Every rule styles the same transfers as ``evaluate`` (each validation content x each style, the
style from a clip of another content, foot lock on) and the panel's four judges score them; the
worst judge is the figure that counts. Rules:

  checkpoint      what ``msxfer transfer`` does today (whole-clip mean and std, style offsets)
  checkpoint-sK   the checkpoint's target with the offset of the log std from the content's own taken K
                  times (checkpoint-mK: of the mean)
  plain           the paper's AdaIN: the style clip's own whole-clip mean and std (no offsets; what
                  a style the checkpoint never saw could be carried by)
  bands-K         the latent cut into K frequency bands (``model.bands``); each band's per-channel
                  std, and the mean, moved by style offsets fitted on the training files' band
                  statistics (``style_offsets``), as the checkpoint's are on whole-clip statistics
  plain-bands-K   the style clip's own band statistics (the paper's AdaIN, per band)
  moments-G       the checkpoint's mean and std, and beyond them the shape of each channel's
                  distribution over the clip (skewness, kurtosis and the rest: its standardised
                  quantiles at QUANTILES) moved by per-(style, action) offsets fitted on the training
                  files' quantiles, G times; applied as a monotone map of each channel's values, so
                  no frame moves in time (AStF's higher moments); on a checkpoint with
                  no style map (plain AdaIN, an unseen style) the style clip's own quantiles
  nf-...          the same, with no flow (AdaIN on the normalised input features: the baseline)

Offsets are fitted here on the training files proper (never validation or test files).
"""
from __future__ import annotations

from dataclasses import replace
import time
import warnings

import numpy as np
import torch

from common import panel, parser, single_thread, split_and_checkpoint, style_pairs, training_reader
from msxfer import pipeline as TR
from msxfer.evaluation.baseline import no_flow_checkpoint
from msxfer.style_offsets import fit_style_map

FOOT_LOCK = True  # --no-foot-lock: False
BY_ACTION = False  # --by-action: True


# ---- band statistics (prototype) ----
def lowpass(z: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian low-pass of ``z (C, T)`` along time, edges reflected."""
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    T = z.shape[1]
    idx = np.arange(-r, T + r)
    idx = np.abs(idx)
    idx = np.where(idx >= T, 2 * (T - 1) - idx, idx)
    idx = np.clip(idx, 0, T - 1)
    zp = z[:, idx]
    out = np.zeros_like(z)
    for i, w in enumerate(k):
        out += w * zp[:, i:i + T]
    return out


def bands(z: np.ndarray, sigmas: tuple[float, ...]) -> tuple[np.ndarray, list[np.ndarray]]:
    """``z (C, T)`` = mean + sum of bands (finest first)."""
    mean = z.mean(1, keepdims=True)
    parts, prev = [], z
    for s in sigmas:
        low = lowpass(z, s)
        parts.append(prev - low)
        prev = low
    parts.append(prev - mean)
    return mean, parts


def band_stats(z: np.ndarray, sigmas) -> tuple[np.ndarray, np.ndarray]:
    mean, parts = bands(z, sigmas)
    std = np.stack([np.sqrt(p.var(1) + 1e-5) for p in parts], 1)  # (C, K)
    return mean[:, 0], std


def band_adain(z: np.ndarray, sigmas, mean_t: np.ndarray, std_t: np.ndarray) -> np.ndarray:
    mean, parts = bands(z, sigmas)
    out = np.repeat(mean_t[:, None], z.shape[1], 1)
    for k, p in enumerate(parts):
        s = np.sqrt(p.var(1) + 1e-5)
        out = out + p * (std_t[:, k] / s)[:, None]
    return out


SIGMAS = {1: (), 2: (2.0,), 3: (1.0, 4.0), 4: (1.0, 2.0, 6.0), 5: (1.0, 2.0, 4.0, 8.0)}


QUANTILES = np.linspace(0.05, 0.95, 9)


def std_quantiles(z: np.ndarray) -> np.ndarray:
    """Standardised quantiles ``(C, K)`` of each channel of ``z (C, T)`` over time."""
    u = (z - z.mean(1, keepdims=True)) / (z.std(1, keepdims=True) + 1e-6)
    return np.quantile(u, QUANTILES, axis=1).T


def reshape_channels(z: np.ndarray, q_c: np.ndarray, q_t: np.ndarray) -> np.ndarray:
    """``z (C, T)`` with each channel's standardised values moved from quantiles ``q_c`` to ``q_t``
    (``(C, K)``, ``q_t`` sorted): piecewise linear between the knots, a constant shift past them, so
    monotone; then restandardised to the channel's own mean and std."""
    m, sd = z.mean(1, keepdims=True), z.std(1, keepdims=True) + 1e-6
    u = (z - m) / sd
    v = np.stack([u[i] + np.interp(u[i], q_c[i], q_t[i] - q_c[i]) for i in range(len(u))])
    v = (v - v.mean(1, keepdims=True)) / (v.std(1, keepdims=True) + 1e-6)
    return m + sd * v


def train_quantile_cells(ck, split, read):
    """Per-(style, action) mean standardised quantiles ``(S, A, C*K)`` of the training files' latents
    (the checkpoint's style map's classes and actions; a missing cell takes its style's mean)."""
    smap = ck.style_map
    names, actions = list(smap.classes), list(smap.actions) or [None]
    acc: dict = {}
    for it, m in zip(split.train, read()):
        if it.style not in names or (smap.actions and it.content not in actions):
            continue
        try:
            _, z = latent(ck, m, it.path.name)
        except TR.TransferError:
            continue
        key = (names.index(it.style), actions.index(it.content) if smap.actions else 0)
        acc.setdefault(key, []).append(std_quantiles(z.double().numpy()).reshape(-1))
    D = len(next(iter(acc.values()))[0])
    cells = np.zeros((len(names), len(actions), D))
    for s in range(len(names)):
        own = [np.mean(v, 0) for (a, _), v in acc.items() if a == s]
        for k in range(len(actions)):
            cells[s, k] = np.mean(acc[(s, k)], 0) if (s, k) in acc else np.mean(own, 0)
    return cells


def latent(ck, motion, name):
    p = TR.prepare(motion, ck, name)
    z = TR.encode_many(ck, [(p.x, p.r)])[0]
    return p, z


def finish_outputs(ck, p, c, zs, styles, outs, rows) -> None:
    """Decode the styled latents ``zs`` (one per style of ``styles``) of content ``c`` (prepared ``p``) and
    finish them as the CLI does (foot lock as asked; unchecked: ``score`` counts the refusals), appended
    to ``outs``, with ``(c, style)`` to ``rows``."""
    dec = TR.decode_many(ck, [(zz, p.r, p.x.shape[-1]) for zz in zs])
    for s, d in zip(styles, dec):
        outs.append(TR.finish(p, d, ck, FOOT_LOCK, check=False))
        rows.append((c, s))


def main() -> None:
    global FOOT_LOCK, BY_ACTION
    ap = parser(__doc__, data=True, checkpoint=True, split="validation")
    ap.add_argument("--rules", default="checkpoint,bands-3", help="comma-separated rules")
    ap.add_argument("--strength", type=float, default=1.0)
    ap.add_argument("--limit", type=int, default=0, help="every Nth content only (quick looks)")
    ap.add_argument("--no-foot-lock", action="store_true", help="outputs without the foot lock")
    ap.add_argument("--by-action", action="store_true", help="the scores per action too")
    args = ap.parse_args()
    FOOT_LOCK, BY_ACTION = not args.no_foot_lock, args.by_action
    single_thread()
    warnings.simplefilter("ignore")
    t0 = time.time()
    split, ck = split_and_checkpoint(args.data, args.split, args.checkpoint)
    clips = split.test[::args.limit] if args.limit else split.test
    read = training_reader(split)
    members = panel(split, ck, read)
    pick, styles = style_pairs(clips, 0)
    nf = {}
    print(f"{len(clips)} {args.split} contents x {len(styles)} styles at strength {args.strength:g} "
          f"({time.time() - t0:.0f} s to load)", flush=True)
    for rule in args.rules.split(","):
        t1 = time.time()
        base_ck = ck
        r = rule
        if r.startswith("nf-"):
            if "ck" not in nf:  # offsets fitted without the checkpoint's held-out actions, as its own were
                held = set(ck.extra.get("holdout_contents", []))
                kept = [(it, m) for it, m in zip(split.train, read()) if it.content not in held]
                nf["ck"] = no_flow_checkpoint(ck, [it for it, _ in kept], [m for _, m in kept])
            base_ck, r = nf["ck"], r[3:]
        outs, rows = run_rule(r, base_ck, clips, split, read, pick, styles, args.strength)
        score(rule, members, outs, rows, styles, time.time() - t1, ck)


def train_band_map(ck, split, read, sigmas):
    styles = list(ck.style_map.classes) if ck.style_map is not None else sorted({it.style for it in split.train})
    contents = sorted({it.content for it in split.train if it.content})
    M, S, si, ci = [], [], [], []
    for it, m in zip(split.train, read()):
        if it.style not in styles:
            continue
        try:
            _, z = latent(ck, m, it.path.name)
        except TR.TransferError:
            continue
        mean, std = band_stats(z.double().numpy(), sigmas)
        M.append(mean)
        S.append(std.T.reshape(-1))  # band-major
        si.append(styles.index(it.style))
        ci.append(contents.index(it.content) if it.content else -1)
    return fit_style_map(np.stack(M), np.stack(S), np.array(si), np.array(ci), styles, contents)


def map_target(smap, mean, std, weights):
    f = np.concatenate([mean, np.log(std.T.reshape(-1))])
    q = smap.action_probabilities(f)
    move = np.einsum("k,s,skd->d", q, weights - smap.probabilities(f), smap.cells)
    g = f + move
    C = len(mean)
    return g[:C], np.exp(g[C:]).reshape(-1, C).T


def run_rule(rule, ck, clips, split, read, pick, styles, strength):
    prepared = [latent(ck, c.motion, c.name) for c in clips]
    outs, rows = [], []
    if rule == "plain":  # the paper's AdaIN: the style clip's own whole-clip statistics, no offsets
        ck = replace(ck, style_map=None)
        rule = "checkpoint"
    if rule == "checkpoint-A":  # one offset per style, whatever the action (the style map's A alone)
        ck = replace(ck, style_map=action_free_map(ck, split, read))
        rule = "checkpoint"
    if rule.startswith("checkpoint"):
        stats = [TR.style_from_motions([(c.motion, c.name)], ck) for c in clips]
        if rule != "checkpoint":
            for c, st in zip(clips, stats):
                w = st.weights
                if rule == "checkpoint-named":  # what ``--style NAME`` gives: the true style, one-hot
                    st.weights = ck.style_map.named(c.style)
                elif rule == "checkpoint-sharp":  # the style clip's most likely style, one-hot
                    st.weights = np.eye(len(w))[int(np.argmax(w))]
                elif rule.startswith("checkpoint-t"):  # temperature: w ** (1/t), renormalised
                    t = float(rule[len("checkpoint-t"):])
                    st.weights = w ** (1 / t) / (w ** (1 / t)).sum()
        # checkpoint-sK / checkpoint-mK: the offset of the log std (of the mean) from the content's
        # own statistics taken K times, the other as the checkpoint gives it
        gain = {"s": 1.0, "m": 1.0}
        if rule[len("checkpoint-"):len("checkpoint-") + 1] in gain and rule[len("checkpoint-") + 1:][:1].isdigit():
            gain[rule[len("checkpoint-")]] = float(rule[len("checkpoint-") + 1:])
        for i, c in enumerate(clips):
            p, z = prepared[i]
            zs = []
            for s in styles:
                st = stats[pick[(i, s)]]
                mean_t, std_t = TR.target_stats(z[None], st, ck)
                if gain != {"s": 1.0, "m": 1.0}:
                    mean_c, std_c = TR.style_stats(z[None])
                    mean_c, std_c = mean_c[0, :, 0], std_c[0, :, 0]
                    std_t = std_c * (std_t / std_c) ** gain["s"]
                    mean_t = mean_c + gain["m"] * (mean_t - mean_c)
                zs.append(TR.adain(z[None], mean_t, std_t, strength, channels=TR.style_channel_mask(ck))[0])
            finish_outputs(ck, p, c, zs, styles, outs, rows)
        return outs, rows
    if rule.startswith("moments"):
        return run_moments(ck, clips, split, read, pick, styles, strength, prepared,
                           float(rule.split("-")[1]) if "-" in rule else 1.0)
    if rule == "residual":
        return run_residual(ck, clips, split, read, pick, styles, strength, prepared)
    plain = rule.startswith("plain-")
    K = int(rule.split("-")[-1])
    sig = SIGMAS[K]
    zn = [z.double().numpy() for _, z in prepared]
    bs = [band_stats(z, sig) for z in zn]
    smap = None if plain else train_band_map(ck, split, read, sig)
    weights = None if plain else [smap.probabilities(np.concatenate([m, np.log(s.T.reshape(-1))])) for m, s in bs]
    dtype = prepared[0][1].dtype
    for i, c in enumerate(clips):
        p, z = prepared[i]
        zs = []
        for s in styles:
            j = pick[(i, s)]
            if plain:
                mt, st = bs[j]
            else:
                mt, st = map_target(smap, *bs[i], weights[j])
            styled = band_adain(zn[i], sig, mt, st)
            zz = strength * styled + (1 - strength) * zn[i]
            zs.append(torch.as_tensor(zz, dtype=dtype))
        finish_outputs(ck, p, c, zs, styles, outs, rows)
    return outs, rows


def training_stats(ck, split, read, names, actions):
    """Whole-clip latent ``f = concat(mean, log std)`` of the training files of the styles ``names``
    and the actions ``actions`` (others, and clips too short for the model, left out), with their
    style and action indices: ``(F (N, D), style (N,), action (N,))``."""
    from msxfer.style_offsets import stat_vector
    F, si, ci = [], [], []
    for it, m in zip(split.train, read()):
        if it.style not in names or it.content not in actions:
            continue
        try:
            st = TR.style_from_motions([(m, it.path.name)], ck)
        except TR.TransferError:
            continue
        F.append(stat_vector(st.mean, st.std))
        si.append(names.index(it.style))
        ci.append(actions.index(it.content))
    return np.array(F), np.array(si), np.array(ci)


def action_free_map(ck, split, read):
    """The checkpoint's style map with the per-action offsets replaced by the additive style offsets
    A (fitted here on the training files' whole-clip latent statistics, held-out actions left out)."""
    from msxfer.style_offsets import fit_offsets
    smap = ck.style_map
    held = set(ck.extra.get("holdout_contents", []))
    names, actions = list(smap.classes), sorted({it.content for it in split.train if it.content not in held})
    F, si, ci = training_stats(ck, split, read, names, actions)
    A = fit_offsets(F, si, ci, len(names))
    return replace(smap, actions=[], action_coef=np.zeros((0, A.shape[1])), action_intercept=np.zeros(0),
                   cells=A[:, None])


def additive(f, s_idx, c_idx, n_s, n_c):
    """Least squares f ~ mu + A[s] + B[k], A and B centred: (mu, A (n_s, D), B (n_c, D))."""
    X = np.zeros((len(f), 1 + n_s + n_c))
    X[:, 0] = 1
    X[np.arange(len(f)), 1 + s_idx] = 1
    X[np.arange(len(f)), 1 + n_s + c_idx] = 1
    # centring constraints as extra rows (sum A = 0, sum B = 0)
    C = np.zeros((2, X.shape[1]))
    C[0, 1:1 + n_s] = 1
    C[1, 1 + n_s:] = 1
    coef, *_ = np.linalg.lstsq(np.vstack([X, 1e3 * C]), np.vstack([f, np.zeros((2, f.shape[1]))]), rcond=None)
    return coef[0], coef[1:1 + n_s], coef[1 + n_s:]


def run_residual(ck, clips, split, read, pick, styles, strength, prepared):
    """f_target = f_c - p(f_c) @ A + (f_s - mu - q(f_s) @ B): the content's estimated style part out,
    the style clip's whole residual after its action's mean (any style, seen or not) in."""
    from msxfer.style_offsets import split_vector, stat_vector
    smap = ck.style_map
    names, actions = list(smap.classes), list(smap.actions)
    F, si, ci = training_stats(ck, split, read, names, actions)
    mu, A, B = additive(F, si, ci, len(names), len(actions))
    stats = [TR.style_from_motions([(c.motion, c.name)], ck) for c in clips]
    fs = [stat_vector(st.mean, st.std) for st in stats]
    dtype = prepared[0][1].dtype
    outs, rows = [], []
    for i, c in enumerate(clips):
        p, z = prepared[i]
        zs = []
        for s in styles:
            j = pick[(i, s)]
            part_s = fs[j] - mu - smap.action_probabilities(fs[j]) @ B
            target = fs[i] - smap.probabilities(fs[i]) @ A + part_s
            m, sd = split_vector(target)
            zs.append(TR.adain(z[None], torch.as_tensor(m, dtype=dtype), torch.as_tensor(sd, dtype=dtype),
                               strength)[0])
        finish_outputs(ck, p, c, zs, styles, outs, rows)
    return outs, rows


def run_moments(ck, clips, split, read, pick, styles, strength, prepared, gain):
    """The checkpoint's target mean and std, with each channel's distribution shape moved by the
    quantile offsets of the change of style in the content's own action (``train_quantile_cells``)."""
    from msxfer.style_offsets import stat_vector
    smap = ck.style_map
    cells = train_quantile_cells(ck, split, read) if smap is not None else None
    stats = [TR.style_from_motions([(c.motion, c.name)], ck) for c in clips]
    own = [std_quantiles(z.double().numpy()) for _, z in prepared]  # each clip's shape (plain: the target)
    dtype = prepared[0][1].dtype
    outs, rows = [], []
    for i, c in enumerate(clips):
        p, z = prepared[i]
        zn, q_c = z.double().numpy(), own[i]
        mean_c, std_c = TR.style_stats(z[None])
        f = stat_vector(mean_c[0, :, 0].double().numpy(), std_c[0, :, 0].double().numpy())
        pc, qa = (smap.probabilities(f), smap.action_probabilities(f)) if smap is not None else (None, None)
        zs = []
        for s in styles:
            st = stats[pick[(i, s)]]
            if smap is None:
                move = own[pick[(i, s)]] - q_c
            else:
                move = np.einsum("k,s,skd->d", qa, st.weights - pc, cells).reshape(q_c.shape)
            q_t = np.sort(q_c + gain * move, axis=1)
            shaped = torch.as_tensor(reshape_channels(zn, q_c, q_t), dtype=dtype)
            mean_t, std_t = TR.target_stats(z[None], st, ck)
            zz = TR.adain(shaped[None], mean_t, std_t, 1.0, channels=TR.style_channel_mask(ck))[0]
            zs.append(strength * zz + (1 - strength) * z)
        finish_outputs(ck, p, c, zs, styles, outs, rows)
    return outs, rows


def refused_as_implausible(ck, rows, outs) -> list[bool]:
    """Whether ``transfer`` would refuse each output: the pipeline's own check
    (``pipeline.implausible_many``) on each content as the pipeline prepares it, so that a file on
    another skeleton is measured in its own up axis and size as read from a frame that stands (its rest
    pose may not: Bandai-Namco's lies along one axis); a miss for every judge."""
    items: dict = {}
    for c, _ in rows:
        if c.name not in items:
            items[c.name] = TR.prepare(c.motion, ck, c.name)
    return [v is not None for v in TR.implausible_many([items[c.name] for c, _ in rows], outs)]


def score(rule, members, outs, rows, styles, secs, ck):
    cells = []
    worst_s, worst_c = 1.0, 1.0
    per_style_worst = {s: 1.0 for s in styles}
    refused = refused_as_implausible(ck, rows, outs)
    for m in members:
        ps, pc = m.judge.predict(outs)
        hit = np.array([p == s and not r for p, (c, s), r in zip(ps, rows, refused)])
        known = [(None if r else p, c.content) for p, (c, s), r in zip(pc or [], rows, refused)
                 if c.content in m.judge.content_names]
        kept = np.mean([a == b for a, b in known]) if known else float("nan")
        own = np.mean([p == c.style for p, (c, s) in zip(ps, rows) if s != c.style])
        cells.append(f"{m.name} {hit.mean():.1%}/{kept:.1%} (own {own:.0%})")
        worst_s, worst_c = min(worst_s, hit.mean()), min(worst_c, kept)
        for s in styles:
            per_style_worst[s] = min(per_style_worst[s], hit[[t == s for _, t in rows]].mean())
    print(f"{rule:18s} worst {worst_s:.1%} / {worst_c:.1%} | " + " | ".join(cells)
          + f" | refused {np.mean(refused):.1%} | {secs:.0f} s", flush=True)
    print("   per style (worst): " + " ".join(f"{s} {v:.0%}" for s, v in per_style_worst.items()), flush=True)
    if BY_ACTION:
        for action in sorted({c.content for c, _ in rows}):
            sel = np.array([c.content == action for c, _ in rows])
            cells, ws, wc = [], 1.0, 1.0
            for m in members:
                ps, pc = m.judge.predict([o for o, k in zip(outs, sel) if k])
                sub = [r for r, k in zip(rows, sel) if k]
                hit = np.mean([p == s for p, (c, s) in zip(ps, sub)])
                kept = np.mean([p == c.content for p, (c, s) in zip(pc, sub)]) if pc is not None else float("nan")
                ws, wc = min(ws, hit), min(wc, kept)
                cells.append(f"{m.name} {hit:.0%}/{kept:.0%}")
            print(f"   {action:6s} ({sel.sum():3d}) worst {ws:.1%} / {wc:.1%} | " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
