"""The demo's figures of a scored session (``eval/session_score.FrameSeries``): ``skeletons.png`` (top and side
views of the estimate, the wearer's ground truth, the interactee and the scene at a few instants) and ``error.png``
(error and latency over time). The offline evaluation's plots are ``eval/report.py``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from seeme_ros.eval.session_score import FrameSeries

SKELETON_INSTANTS = 4
COLORS = {"gt": "#222222", "est": "#d62728", "inter": "#1f77b4", "scene": "#bbbbbb", "cam": "#2ca02c"}


def _draw_skeleton(ax, pts2d, color, lw=1.8, ls="-", label=None, zorder=3):
    from seeme_ros.body.skeleton import BONES

    for k, (a, b) in enumerate(BONES):
        ax.plot(pts2d[[a, b], 0], pts2d[[a, b], 1], color=color, lw=lw, ls=ls, solid_capstyle="round",
                label=label if k == 0 else None, zorder=zorder)  # fmt: skip
    ax.scatter(pts2d[:, 0], pts2d[:, 1], s=5, color=color, zorder=zorder + 1)


def figure_skeletons(res, fs: FrameSeries, path: Path, title: str) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steady = np.flatnonzero(fs.index >= res.window_frames - 1)
    if steady.size == 0:
        steady = np.arange(len(fs.stamps))
    if steady.size == 0:
        return None
    k = min(SKELETON_INSTANTS, steady.size)
    picks = steady[np.linspace(0, steady.size - 1, k + 2)[1:-1].round().astype(int)] if steady.size > k else steady
    fig, axes = plt.subplots(2, len(picks), figsize=(4.2 * len(picks), 7.8), squeeze=False, layout="constrained",
                             gridspec_kw={"height_ratios": [1.0, 0.62]})
    scene = res.data.scene
    for c, p in enumerate(picks):
        est = fs.est_joints[p]
        gt = fs.gt_joints[p] if fs.has_gt[p] else None
        inter = fs.inter_joints[p] if np.isfinite(fs.inter_joints[p]).all() else None
        ref = gt if gt is not None else est
        centre = ref[0].copy()
        if inter is not None:
            centre[:2] = 0.5 * (ref[0, :2] + inter[0, :2])
        # side view: horizontal axis along wearer -> interactee (or the wearer's left when alone)
        u = (inter[0, :2] - ref[0, :2]) if inter is not None else (ref[16, :2] - ref[17, :2])
        u = u / max(np.linalg.norm(u), 1e-6)
        nrm = np.array([-u[1], u[0]])
        span = 1.6 + (0.5 * np.linalg.norm(inter[0, :2] - ref[0, :2]) if inter is not None else 0.0)
        top, side = axes[0, c], axes[1, c]
        if scene is not None and len(scene):
            rel = scene[:, :2] - centre[:2]
            near = np.all(np.abs(rel) < span, axis=1)
            above = near & (scene[:, 2] > np.percentile(scene[:, 2], 2) + 0.08)  # top view: furniture and walls
            top.scatter(scene[above, 0], scene[above, 1], s=1, color=COLORS["scene"], zorder=1, rasterized=True)
            slab = near & (np.abs(rel @ nrm) < 0.4)
            side.scatter(rel[slab] @ u, scene[slab, 2], s=1, color=COLORS["scene"], zorder=1, rasterized=True)

        def to_side(j, centre=centre, u=u):
            return np.stack([(j[:, :2] - centre[:2]) @ u, j[:, 2]], axis=1)

        inter_label = "interactee (ground truth)" if fs.inter_truth else "interactee (as reported to the node)"
        for joints, key, ls, label in ((gt, "gt", "-", "wearer ground truth"), (est, "est", "-", "wearer estimate"),
                                       (inter, "inter", "--", inter_label)):  # fmt: skip
            if joints is None:
                continue
            _draw_skeleton(top, joints[:, :2], COLORS[key], ls=ls, label=label)
            _draw_skeleton(side, to_side(joints), COLORS[key], ls=ls, label=label)
        if np.isfinite(fs.cam_pos[p]).all():
            cp = fs.cam_pos[p]
            top.scatter([cp[0]], [cp[1]], marker="^", s=40, color=COLORS["cam"], zorder=6, label="headset")
            side.scatter([(cp[:2] - centre[:2]) @ u], [cp[2]], marker="^", s=40, color=COLORS["cam"], zorder=6)
        top.set_xlim(centre[0] - span, centre[0] + span)
        top.set_ylim(centre[1] - span, centre[1] + span)
        z0 = float(np.nanmin(ref[:, 2])) - 0.25
        side.set_xlim(-span, span)
        side.set_ylim(z0, z0 + 2.4)
        for ax in (top, side):
            ax.set_aspect("equal")
            ax.grid(True, lw=0.3, alpha=0.5)
        err = ""
        if gt is not None:
            from seeme_ros.metrics import mpjpe

            err = f"\nMPJPE {mpjpe(est[None], gt[None]):.0f} mm, pelvis {np.linalg.norm(est[0] - gt[0]) * 1e3:.0f} mm"
        top.set_title(f"t = {fs.t[p]:.1f} s (frame {fs.index[p]}){err}", fontsize=10)
        top.set_xlabel("world x (m)")
        top.set_ylabel("world y (m)")
        side.set_xlabel("along wearer -> interactee (m)" if inter is not None else "across the wearer (m)")
        side.set_ylabel("world z (m)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), frameon=False, fontsize=10)
    fig.suptitle(f"{title}\ntop: seen from above (grey: scene above the floor); bottom: side view (grey: scene "
                 "near the vertical plane through both people)", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_errors(res, fs: FrameSeries, path: Path, title: str) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from seeme_ros.metrics import pelvis_aligned

    if len(fs.stamps) == 0:
        return None
    has_gt = fs.has_gt.any()
    fig, axes = plt.subplots(2 if has_gt else 1, 1, figsize=(10, 6.4 if has_gt else 3.4), sharex=True, squeeze=False)
    axes = axes[:, 0]
    fill_t = fs.t[fs.index == res.window_frames - 1]
    if has_gt:
        ax = axes[0]
        g = fs.has_gt
        mp = np.linalg.norm(pelvis_aligned(fs.est_joints[g]) - pelvis_aligned(fs.gt_joints[g]), axis=-1).mean(-1)
        wp = np.linalg.norm(fs.est_joints[g] - fs.gt_joints[g], axis=-1).mean(-1)
        ax.plot(fs.t[g], mp * 1e3, color=COLORS["est"], lw=1.3, label="MPJPE (pelvis-aligned)")
        ax.plot(fs.t[g], wp * 1e3, color="#ff7f0e", lw=1.0, alpha=0.8, label="world joint error (no alignment)")
        ax.set_ylabel("error (mm)")
        ax.set_ylim(bottom=0)
        no_inter = ~fs.used_interactee
        if no_inter.any():
            ax.fill_between(fs.t, 0, 1, where=no_inter, transform=ax.get_xaxis_transform(), color="#1f77b4",
                            alpha=0.12, lw=0, label="window without interactee")  # fmt: skip
        ax.legend(loc="upper right", fontsize=9)
        ax.grid(True, lw=0.3, alpha=0.5)
    ax = axes[-1]
    ax.plot(fs.t, fs.latency_ms, color="#555555", lw=1.0, label="latency (image -> estimate, observer)")
    ax.plot(fs.t, fs.node_latency_ms, color="#9467bd", lw=0.8, alpha=0.7, label="latency reported by the node")
    steady = fs.index >= res.window_frames - 1
    if steady.any() and np.isfinite(fs.latency_ms[steady]).any():
        hi = np.nanpercentile(fs.latency_ms[steady], 99.5)
        ax.set_ylim(0, max(hi * 1.3, 50.0))
    ax.axhline(100.0, color="#d62728", lw=0.8, ls=":", label="100 ms")
    ax.set_ylabel("latency (ms)")
    ax.set_xlabel("time since the first headset frame (s)")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="upper right", fontsize=9)
    for a in axes:
        for t in fill_t:
            a.axvline(t, color="#2ca02c", lw=0.8, ls="--")
    axes[0].set_title(f"{title}\n(dashed green: first window complete; earlier frames wait for it)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
