"""Figures of the paper and quality-control figures.

Quality-control figures (speech features, tracked points) are drawn here; the paper's
figures (Fig. 1, 3, 4), the metric bars and the sweep heatmaps in :mod:`facedyn._figures`,
re-exported here. Every figure is a :class:`matplotlib.figure.Figure` drawn without pyplot
(importing facedyn switches no backend) and written through :func:`save_figure`, which fixes
the SVG hash salt and drops the date from the metadata so that reruns give identical files.
"""

from __future__ import annotations

import os

from matplotlib.figure import Figure

from facedyn._figures import (
    plot_dataset_summary,
    plot_error_field,
    plot_filmstrip,
    plot_innovation_histograms,
    plot_metrics_bars,
    plot_pit_histograms,
    plot_point_error_trace,
    plot_score_differences,
    plot_spectra,
    plot_sweep_heatmap,
    save_figure,
    typical_component,
)


def plot_audio_features(features, samples, rate: float, path: str | os.PathLike[str]) -> None:
    """Waveform, periodogram rows over time, and the PCA inputs ``u(t)`` under them.

    Parameters
    ----------
    features : facedyn.audio.AudioFeatures
        ``periodogram`` of shape (T, n_coeffs) over 0 - 8 kHz and ``u`` of shape (T, k).
    samples : array_like of shape (n_samples,) or (n_samples, n_channels)
        The audio the features came from (channels are averaged for display).
    rate : float
        Its sample rate in Hz.
    path : str or os.PathLike
        Output figure (format from the suffix), written with :func:`save_figure`.

    Notes
    -----
    The time axis is in seconds (frame ``t`` at ``t / fps``); the training frames the basis was
    fitted on are shaded in the ``u(t)`` panel. Paper section 3.1.
    """
    import numpy as np

    from facedyn.audio import ANALYSIS_RATE

    x = np.asarray(samples, dtype=np.float64)
    if x.ndim == 2:
        x = (x.T if x.shape[0] <= 8 < x.shape[1] else x).mean(axis=1)
    P = np.asarray(features.periodogram)
    u = np.asarray(features.u)
    fps = float(features.fps)
    T = P.shape[0]
    t_frames = np.arange(T) / fps
    fig = Figure(figsize=(9, 7))
    axes = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [1, 2.5, 1.8]})
    ax_w, ax_s, ax_u = axes
    ax_w.plot(np.arange(x.size) / rate, x, lw=0.4, color="0.3")
    ax_w.set_ylabel("audio")
    ax_w.set_ylim(-1.05 * max(1e-6, np.abs(x).max()), 1.05 * max(1e-6, np.abs(x).max()))
    half = 0.5 / fps
    img = ax_s.imshow(
        P.T,
        origin="lower",
        aspect="auto",
        interpolation="nearest",
        extent=(-half, (T - 1) / fps + half, 0.0, ANALYSIS_RATE / 2000.0),
        cmap="magma",
    )
    ax_s.set_ylabel("frequency (kHz)")
    label = "log power" if features.log_power else "power"
    fig.colorbar(img, ax=axes.tolist(), shrink=0.35, anchor=(0.0, 0.55), label=label)
    for i in range(u.shape[1]):
        ax_u.plot(t_frames, u[:, i], lw=1.0, label=f"$u_{i + 1}$")
    a, b = features.train_frames
    ax_u.axvspan(a / fps - half, (b - 1) / fps + half, color="0.9", zorder=0, label="train")
    ax_u.set_ylabel("u(t)")
    ax_u.set_xlabel("time (s)")
    ax_u.set_xlim(-half, (T - 1) / fps + half)  # the video's frames (the audio may run longer)
    ax_u.legend(loc="upper right", ncol=u.shape[1] + 1, fontsize="small")
    ax_s.set_title(
        f"{P.shape[1]} periodogram bands, lead {features.lead_ms:.0f} ms"
        f"{' (estimated)' if features.lead_estimated else ''}"
    )
    save_figure(fig, path)


def plot_tracked_points(tracks: object, path: str | os.PathLike[str]) -> None:
    """Quality-control figure of the tracked point set (the paper's Fig. 2).

    The reference frame with the outline of the detection mask, the kept points and their
    Delaunay mesh (``scipy.spatial.Delaunay``), which is also the mesh the renderer warps.

    Parameters
    ----------
    tracks : facedyn.tracking.Tracks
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


__all__ = [
    "plot_audio_features",
    "plot_dataset_summary",
    "plot_error_field",
    "plot_filmstrip",
    "plot_innovation_histograms",
    "plot_metrics_bars",
    "plot_pit_histograms",
    "plot_point_error_trace",
    "plot_score_differences",
    "plot_spectra",
    "plot_sweep_heatmap",
    "plot_tracked_points",
    "save_figure",
    "typical_component",
]
