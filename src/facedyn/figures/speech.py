"""Quality-control figure of the speech input: the waveform and its periodogram features."""

from __future__ import annotations

import os

from matplotlib.figure import Figure

from facedyn.figures._style import save_figure

__all__ = [
    "plot_audio_features",
]


def plot_audio_features(features, samples, rate: float, path: str | os.PathLike[str]) -> None:
    """Waveform, periodogram rows over time, and the PCA inputs ``u(t)`` under them.

    Parameters
    ----------
    features : facedyn.speech.features.AudioFeatures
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

    from facedyn.speech.features import ANALYSIS_RATE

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
