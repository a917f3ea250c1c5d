"""Quality-control figure of the tracker: the tracked points over the first frame (Fig. 2)."""

from __future__ import annotations

import os

from matplotlib.figure import Figure

from facedyn.figures._style import save_figure

__all__ = [
    "plot_tracked_points",
]


def plot_tracked_points(tracks: object, path: str | os.PathLike[str]) -> None:
    """Quality-control figure of the tracked point set (the paper's Fig. 2).

    The reference frame with the outline of the detection mask, the kept points and their
    Delaunay mesh (``scipy.spatial.Delaunay``), which is also the mesh the renderer warps.

    Parameters
    ----------
    tracks : facedyn.tracking.params.Tracks
        Uses ``reference_frame`` (H, W, 3), ``reference_points`` (l, 2), ``mask_polygon``.
    path : str or path-like
        Output figure (format from the suffix).

    References
    ----------
    P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion
    Driven by Speech", ECCV 2004, Fig. 2.
    """
    import numpy as np
    from scipy.spatial import Delaunay

    frame = np.asarray(tracks.reference_frame)
    pts = np.asarray(tracks.reference_points, dtype=float)
    poly = np.asarray(tracks.mask_polygon, dtype=float).reshape(-1, 2)
    h, w = frame.shape[:2]
    fig = Figure(figsize=(6.0, 6.0 * h / w))
    ax = fig.subplots()
    ax.imshow(frame, interpolation="nearest")
    if len(poly) >= 2:
        closed = np.vstack([poly, poly[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="yellow", lw=1.2, label="mask")
    if len(pts) >= 3:
        tri = Delaunay(pts)
        ax.triplot(pts[:, 0], pts[:, 1], tri.simplices, color="cyan", lw=0.5, alpha=0.8)
    ax.plot(pts[:, 0], pts[:, 1], "r.", ms=3, label=f"{len(pts)} points")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_axis_off()
    ax.legend(loc="lower right", fontsize="small")
    n_frames = int(np.asarray(tracks.points).shape[0])
    ax.set_title(f"tracked points on the reference frame ({n_frames} frames)")
    save_figure(fig, path)
