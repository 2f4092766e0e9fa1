"""`pneuctl plot job.json -o DIR`: pictures of a planned job like thesis Figs. 6.14-6.16 and 6.13(b).

Per layer, ``layer_NNN.png`` with (a) the sub-paths (thesis optimizer: after modified-DFS, each in its
DFS direction, labelled A->B, C->D, ... as the thesis does; best optimizer: its print runs) and (b) the
path after optimisation: print runs solid, travel links dashed with arrows, start and end marked.
``path_3d.png`` shows the whole path. Drawn with matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pneu.errors import UserError

MAX_LAYER_PNGS = 400


def register(sub) -> None:
    p = sub.add_parser("plot", help="draw a job: per-layer sub-paths and links, and a 3D view (PNG)")
    p.add_argument("job", help="job.json")
    p.add_argument("-o", "--output", required=True, help="directory for the PNGs")
    p.add_argument("--layers", default=None, help="layers to draw, e.g. 1,2,5 (default: all, at most "
                                                  f"{MAX_LAYER_PNGS})")
    p.set_defaults(func=run)


def _letters(k: int) -> str:
    s = ""
    k += 1
    while k:
        k, r = divmod(k - 1, 26)
        s = chr(65 + r) + s
    return s


def _visit_order(layer) -> np.ndarray:
    """The layer's printed points in order (the junction of two print segments counted once)."""
    chunks, prev = [], None
    for s in layer.segments:
        if s.kind == "print":
            chunks.append(s.points[1:] if prev == "print" else s.points)
        prev = s.kind
    return np.concatenate(chunks) if chunks else np.zeros((0, 3))


def _subpaths(layer, pieces):
    """Sub-paths in their own (DFS) direction, from the job's ``pieces_per_layer`` record."""
    pts = _visit_order(layer)
    out, at = {}, 0
    for gene, rev, n in pieces:
        part = pts[at:at + n]
        at += n
        out.setdefault(0 if gene <= 1 else gene, []).append((gene, part[::-1] if rev else part))
    paths = []
    for key in sorted(out):
        parts = sorted(out[key], key=lambda t: t[0])  # the starter (gene 0) before the rest of Sub-path 1
        paths.append(np.concatenate([p for _, p in parts]))
    return paths


def draw_layer(ax_a, ax_b, layer, k, pieces, optimizer):
    import matplotlib.pyplot as plt
    cmap = plt.get_cmap("tab10")
    pts = _visit_order(layer)
    subs = _subpaths(layer, pieces) if pieces is not None else [s.points for s in layer.segments if s.kind == "print"]
    for ax in (ax_a, ax_b):
        ax.plot(pts[:, 0], pts[:, 1], "o", color="0.75", ms=3, zorder=1)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
    label_them = len(subs) <= 26
    for n, sp in enumerate(subs):
        c = cmap(n % 10)
        ax_a.plot(sp[:, 0], sp[:, 1], "-", color=c, lw=1.6, zorder=2)
        if label_them:
            a, b = _letters(2 * n), _letters(2 * n + 1)
            ax_a.annotate(a, sp[0, :2], color=c, fontsize=9, weight="bold", xytext=(3, 3), textcoords="offset points")
            ax_a.annotate(b, sp[-1, :2], color=c, fontsize=9, weight="bold", xytext=(3, -10), textcoords="offset points")
            if len(sp) > 1:
                ax_a.annotate("", sp[1, :2], sp[0, :2], arrowprops=dict(arrowstyle="->", color=c))
    name = "sub-paths after modified-DFS" if optimizer == "thesis" else "print runs"
    ax_a.set_title(f"(a) layer {k + 1}: {len(subs)} {name}", fontsize=9)
    travels = 0
    for s in layer.segments:
        p = s.points
        if s.kind == "print":
            ax_b.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.6, zorder=2)
        elif np.abs(p[-1, 2] - layer.z) < 1e-9 and np.abs(p[0, 2] - layer.z) < 1e-9:
            travels += 1
            ax_b.annotate("", p[-1, :2], p[0, :2], zorder=3,
                          arrowprops=dict(arrowstyle="->", color="tab:red", ls="--", lw=1.2))
    if len(pts):
        ax_b.plot(*pts[0, :2], "g^", ms=9, zorder=4, label="start")
        ax_b.plot(*pts[-1, :2], "ks", ms=7, zorder=4, label="end")
        ax_b.legend(loc="upper right", fontsize=7)
    after = "after modified-GA" if optimizer == "thesis" else "after optimisation"
    ax_b.set_title(f"(b) {after}: {travels} travel links (dashed)", fontsize=9)


def run(args) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pneu import job as jobmod
    job = jobmod.load(args.job)
    out = Path(args.output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{out}: cannot create the output directory: {exc}") from None
    if args.layers:
        try:
            wanted = [int(s) - 1 for s in args.layers.split(",")]
        except ValueError:
            raise UserError(f"--layers: expected numbers like 1,2,5, got {args.layers!r}") from None
        bad = [w + 1 for w in wanted if not 0 <= w < len(job.layers)]
        if bad:
            raise UserError(f"--layers: layer {bad[0]} does not exist (the job has {len(job.layers)})")
    else:
        wanted = list(range(min(len(job.layers), MAX_LAYER_PNGS)))
    pieces_all = job.stats.get("pieces_per_layer")
    optimizer = job.stats.get("optimizer", "")
    written = []
    for k in wanted:
        layer = job.layers[k]
        fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11, 5.2))
        pieces = pieces_all[k] if isinstance(pieces_all, list) and k < len(pieces_all) else None
        draw_layer(ax_a, ax_b, layer, k, pieces, optimizer)
        fig.suptitle(f"{job.name}: layer {k + 1} (z = {layer.z:g} mm)", fontsize=11)
        fig.tight_layout()
        path = out / f"layer_{k + 1:03d}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    for layer in job.layers:
        for s in layer.segments:
            p = s.points
            if s.kind == "print":
                ax.plot(p[:, 0], p[:, 1], p[:, 2], "-", color="tab:blue", lw=0.8)
            else:
                ax.plot(p[:, 0], p[:, 1], p[:, 2], "--", color="tab:red", lw=0.6)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(f"{job.name}: whole path (print solid, travel dashed)")
    path = out / "path_3d.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    print(f"{out}: {len(written)} PNGs ({len(written) - 1} layers + path_3d.png)")
    return 0
