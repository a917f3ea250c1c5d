"""The cross-validation protocol of the paper (section 6) on one test part, for sampled motion.

Fit the model on the training frames, synthesize the test frames from their speech alone and
compare with the tracked points of those frames. :func:`evaluate_split` does this for the
decoupled model (its deterministic part, Gaussian innovations of the same covariance, and the
full model with ICA innovations) and for the baselines of :mod:`facedyn.evaluate.baselines` (fitted
on
exactly the model's training sequences, each also sampled with Gaussian noise of its residual
covariance), and scores every method with the same rules: the metrics of
:mod:`facedyn.evaluate.metrics` and the scores of sampled motion of :mod:`facedyn.evaluate.scores`.

Only measured samples are scored: a test sample counts where the tracker measured it
(``Tracks.valid``) inside a tracked segment; filled samples and frames outside the segments are
left out and counted (``meta["excluded"]``). A metric that is undefined for a method is NaN in
:attr:`Evaluation.table`, ``null`` in the JSON, and listed with its reason in
``meta["undefined"]``.

The test part is scored as a whole (:attr:`Evaluation.table`) and unit by unit
(:attr:`Evaluation.units`): a unit is what the paired bootstrap of :mod:`facedyn.evaluate.bootstrap`
resamples, a test clip for a split into clips, or a block of ``block_seconds`` for the
paper's half split of one recording.

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, section 6 (cross-validation, Fig. 3).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from facedyn._atomic import atomic_path
from facedyn._version import __version__
from facedyn.errors import InvalidSignalError
from facedyn.evaluate import scores
from facedyn.evaluate.baselines import (
    ARXBaseline,
    LaggedRidgeBaseline,
    MeanShapeBaseline,
    N4SIDBaseline,
    NearestNeighbourBaseline,
    baseline_info,
    sample_gaussian,
)
from facedyn.evaluate.metrics import (
    _points,
    aperture_frames,
    audio_envelope,
    av_offset,
    diversity,
    increment_kurtosis,
    increment_kurtosis_each,
    lip_aperture,
    lip_vertex_error_each,
    lmd_each,
    mouth_points,
    mouth_width,
    remove_time_mean,
    rmse_each,
    series_correlation,
    step_mask,
    velocity_error_each,
)
from facedyn.evaluate.params import EvaluateParams

__all__ = [
    "BASELINES",
    "COLUMNS",
    "METHODS",
    "EvaluateParams",
    "Evaluation",
    "TestPart",
    "TrainingSet",
    "evaluate_observed",
    "evaluate_split",
    "fit_baselines",
    "half_split_units",
    "score_methods",
]


#: The baselines, in the order of the table (each is followed by its ``*_sampled`` version).
BASELINES = ("mean_shape", "nearest_neighbour", "lagged_ridge", "arx", "n4sid_sippy")
#: The model's synthesis modes (eq. 3): innovations 0, Gaussian, or ``D v`` with the ICA
#: densities.
MODES = ("deterministic", "gaussian", "full")
#: Rows of :attr:`Evaluation.table`, in order (``n4sid_sippy*`` only when SIPPY runs).
METHODS = ("truth", *(m for b in BASELINES for m in (b, f"{b}_sampled")), *MODES)
#: Columns of :attr:`Evaluation.table` after ``method``.
COLUMNS = (
    "samples",
    "scored_frames",
    "rmse_px",
    "rmse_norm",
    "rmse_motion_px",
    "lmd_px",
    "lve_px2",
    "velocity_error_px",
    "energy_score",
    "energy_score_motion",
    "variogram_score",
    "coverage_50",
    "coverage_90",
    "pit_deviation",
    "aperture_corr",
    "aperture_corr_landmarks",
    "lsd_aperture_db",
    "lsd_velocity_db",
    "w1_velocity_px",
    "increment_kurtosis",
    "kurtosis_gap",
    "av_offset_frames",
    "av_offset_ms",
    "av_peak_corr",
    "diversity_px",
)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.integer | bool | np.bool_):
        return int(x) if not isinstance(x, bool | np.bool_) else bool(x)
    if isinstance(x, float | np.floating):
        v = float(x)
        return None if not math.isfinite(v) else float(f"{v:.10g}")
    return x


# ----------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class TrainingSet:
    """The model's training sequences, as the baselines get them.

    Attributes
    ----------
    u : list of ndarray of shape (T_k, m), or None
        Speech input of each sequence through the model's basis (None when the baselines
        are fitted already: scoring needs only the training points).
    points : list of ndarray of shape (T_k, l, 2)
        The model's points on those frames (as the model was fitted on them).
    groups : list of int
        The training clip of each sequence (cross-validation holds out whole clips).
    """

    u: list[NDArray[np.float64]] | None
    points: list[NDArray[np.float64]]
    groups: list[int]
    #: What the scoring takes from the training points (checked once, the mouth choice per
    #: number of points), kept for every test clip and protocol scored against this set.
    _scoring: dict[Any, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = len(self.points)
        if not n or len(self.groups) != n or (self.u is not None and len(self.u) != n):
            raise InvalidSignalError(
                "TrainingSet needs one points array, one group (and one u) per training sequence."
            )
        for k, (u, p) in enumerate(zip(self.u or [], self.points, strict=False)):
            if np.asarray(u).shape[0] != np.asarray(p).shape[0]:
                raise InvalidSignalError(
                    f"training sequence {k}: u has {np.asarray(u).shape[0]} frames but points "
                    f"has {np.asarray(p).shape[0]}."
                )

    @property
    def n_frames(self) -> int:
        """Training frames over every sequence."""
        return int(sum(np.asarray(p).shape[0] for p in self.points))


@dataclass(frozen=True)
class TestPart:
    """The test frames of one clip.

    Attributes
    ----------
    points : ndarray of shape (T, l, 2)
        Tracked points of the model's point set (NaN outside the segments): the truth.
    mask : ndarray of shape (T, l), bool
        The samples to score: measured (``Tracks.valid``) inside a tracked segment.
    audio : facedyn.io.media.Audio
        Speech of the test frames (starting at the first test frame).
    units : list of (int, int)
        ``[start, stop)`` frame ranges scored as separate bootstrap units.
    landmark_opening : ndarray of shape (T,) or None
        Inner-lip opening of the landmark detector per frame, px (NaN where no face was
        found): an independent truth of the aperture.
    lips : (ndarray of int, ndarray of int) or None
        Upper- and lower-lip points (:func:`facedyn.evaluate.metrics.lip_points`), which define the
        aperture; None: the spread of the mouth points that move most.
    """

    points: NDArray[np.float64]
    mask: NDArray[np.bool_]
    audio: Any
    units: list[tuple[int, int]]
    landmark_opening: NDArray[np.float64] | None = None
    lips: tuple[NDArray[np.intp], NDArray[np.intp]] | None = None

    def __post_init__(self) -> None:
        p = np.asarray(self.points)
        if p.ndim != 3 or p.shape[2] != 2 or np.asarray(self.mask).shape != p.shape[:2]:
            raise InvalidSignalError(
                f"TestPart: points must be (T, l, 2) and mask (T, l), got {p.shape} and "
                f"{np.asarray(self.mask).shape}."
            )
        if self.landmark_opening is not None and np.shape(self.landmark_opening) != (p.shape[0],):
            raise InvalidSignalError(
                f"TestPart: landmark_opening must have shape ({p.shape[0]},), got "
                f"{np.shape(self.landmark_opening)}."
            )
        for a, b in self.units:
            if not 0 <= a < b <= p.shape[0]:
                raise InvalidSignalError(f"TestPart: unit [{a}, {b}) is outside 0..{p.shape[0]}.")


def half_split_units(n_frames: int, fps: float, block_seconds: float) -> list[tuple[int, int]]:
    """Consecutive blocks of ``block_seconds`` over ``n_frames`` frames (the last one takes the
    remainder when it is at least half a block, else it joins the one before)."""
    n = max(2, round(float(block_seconds) * float(fps)))
    edges = [*range(0, int(n_frames), n), int(n_frames)]
    if len(edges) > 2 and edges[-1] - edges[-2] < n / 2:
        del edges[-2]
    return [(edges[i], edges[i + 1]) for i in range(len(edges) - 1)]


# ------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Evaluation:
    """Scores of every method on the test part of a split.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per method (``truth`` first: the truth scored against itself, which holds the
        truth's own AV offset and increment kurtosis), columns ``method`` and :data:`COLUMNS`,
        over the whole test part. Sampled methods report the mean of each per-sample metric
        over their samples; the scoring rules use every sample at once.
    units : pandas.DataFrame
        The same columns per bootstrap unit: ``unit``, ``start``, ``stop``, ``method``, ...
    per_point_error : dict of str to ndarray of shape (T, l)
        Euclidean error per frame and point, px (mean over samples; NaN where unscored).
    synth : dict of str to ndarray of shape (T, l, 2)
        Synthesis of each method (the first sample for sampled methods).
    pit : dict of str to ndarray of shape (PIT_BINS,)
        PIT histogram counts of the sampled methods over the whole test part.
    spectra : dict
        ``freqs`` (Hz) and, per method, the PSD of the lip aperture (``aperture``) and of the
        point velocities (``velocity``) over the whole test part (for the figures).
    meta : dict
        ``mouth_idx``, ``mouth_width_px``, ``fps``, ``n_train``, ``n_test``, ``excluded``
        (filled samples and frames outside the segments that were not scored), ``seed``,
        ``samples``, ``skipped`` (method -> why), ``undefined`` (NaN metrics and why),
        ``baselines`` (what each chose), ``facedyn_version``; calibration by frame index of
        the sampled methods: ``coverage_by_frame`` (coverage of every frame ``t`` of the
        part, per level, and the coordinates scored on it, to pool frame ``t`` over clips)
        and ``pit_by_frame`` (PIT histograms of the first, second and last third of the
        frames; see :func:`facedyn.evaluate.scores.coverage_by_frame`,
        :func:`~facedyn.evaluate.scores.pit_by_frame`).
    """

    table: pd.DataFrame
    units: pd.DataFrame
    per_point_error: dict[str, NDArray[np.float64]]
    synth: dict[str, NDArray[np.float64]]
    pit: dict[str, NDArray[np.int64]] = field(default_factory=dict)
    spectra: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def save(
        self,
        tsv_path: str | os.PathLike[str],
        json_path: str | os.PathLike[str],
        units_path: str | os.PathLike[str] | None = None,
    ) -> None:
        """Write the table (TSV, ``%.6f``, ``nan`` for undefined), the JSON (table + meta) and
        the per-unit table (TSV), atomically; the same evaluation gives byte-identical files."""
        with atomic_path(tsv_path) as tmp:
            self.table.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")
        if units_path is not None:
            with atomic_path(units_path) as tmp:
                self.units.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")
        doc = {
            "table": _jsonable(self.table.to_dict(orient="records")),
            "meta": _jsonable(self.meta),
        }
        text = json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"
        with atomic_path(json_path) as tmp:
            tmp.write_text(text, encoding="utf-8")


# ------------------------------------------------------------------------------- scoring
@dataclass(frozen=True)
class _Context:
    mouth_idx: NDArray[np.intp]
    vs_idx: NDArray[np.intp] | None
    width: float
    env: NDArray[np.float64]
    fps: float
    seed: int
    lips: tuple[NDArray[np.intp], NDArray[np.intp]] | None = None
    nperseg: int = 32

    def aperture_frames(self, mask: NDArray) -> NDArray[np.bool_]:
        """Frames whose truth aperture is defined: at least half of each lip's points
        measured (every mouth point without lip points)."""
        if self.lips is None:
            return aperture_frames(mask, self.mouth_idx)
        up, lo = (mask[:, i].mean(axis=1) for i in self.lips)
        return (up >= 0.5) & (lo >= 0.5)

    def aperture(self, points: NDArray, mask: NDArray | None = None) -> NDArray[np.float64]:
        """Aperture per frame (T,).

        With ``mask`` (the truth): from the lip points measured on each frame, NaN where
        undefined (:meth:`aperture_frames`). Without (a method's motion, which has every point
        on every frame): from all of its lip points on every frame. The truth's mask must not
        choose the points of a synthesized aperture: averaging a constant shape over the lip
        points the truth happened to measure gives it a time-varying aperture that follows
        the tracker's dropouts (on GRID s1 the mean shape scored r = 0.6 that way).
        """
        if mask is None:
            if self.lips is None:
                return lip_aperture(points, self.mouth_idx)
            return lip_aperture(points, upper_idx=self.lips[0], lower_idx=self.lips[1])
        ok = self.aperture_frames(mask)
        if self.lips is None:
            ap = lip_aperture(points, self.mouth_idx)
        else:
            y = points[:, :, 1]
            up, lo = self.lips
            mu, ml = mask[:, up].astype(float), mask[:, lo].astype(float)
            with np.errstate(invalid="ignore", divide="ignore"):
                ap = (y[:, lo] * ml).sum(1) / ml.sum(1) - (y[:, up] * mu).sum(1) / mu.sum(1)
        return np.where(ok, ap, np.nan)


def _aperture_spectrum(
    ap: NDArray, valid: NDArray, fps: float, nperseg: int
) -> tuple[NDArray, NDArray]:
    f, p, _ = scores.spectrum(ap, valid, fps, nperseg)
    return f, p


def _velocity_spectrum(pts: NDArray, mask: NDArray, fps: float, nperseg: int):
    """PSD of the point velocities (S, T, l, 2) -> (freqs, psd) over increments measured at
    both ends (per point runs)."""
    S, T = pts.shape[:2]
    if T < 2:
        return np.zeros(1), np.full(1, np.nan)
    v = np.diff(pts, axis=1).reshape(S, T - 1, -1)
    valid = np.repeat(step_mask(mask), 2, axis=1)
    f, p, _ = scores.spectrum(v, valid, fps, nperseg)
    return f, p


#: The levels of the ``coverage_50`` and ``coverage_90`` columns.
COVERAGE_LEVELS = (0.5, 0.9)

#: The audio-visual offset columns, from one offset search per sample.
_AV_COLUMNS = ("av_offset_frames", "av_offset_ms", "av_peak_corr")


def _score_unit(
    truth: NDArray,
    mask: NDArray,
    samples: dict[str, NDArray],
    lm_open: NDArray | None,
    ctx: _Context,
    *,
    keep_details: bool = False,
    columns: frozenset[str] | None = None,
    frames: dict[str, dict[str, NDArray]] | None = None,
) -> tuple[list[dict[str, float]], dict[str, list[str]], dict[str, Any]]:
    """The columns of every method on one stretch of test frames: all of :data:`COLUMNS`,
    or those in ``columns`` (with ``samples`` and ``scored_frames``; a column's value does not
    depend on which others are scored).

    The scores that are means over frames of a value each frame has on its own (the energy
    score, the variogram score, the coverages' integer counts) are returned per frame in
    ``details["frames"]`` (method -> name -> array over the frames); a stretch of those
    frames passes them sliced as ``frames`` and takes its means from them instead of scoring
    again: the same values, so the same means. The PIT values of each sampled method are in
    ``details["pit_values"]`` (the draws :func:`_by_frame` makes again with the same seed).
    """
    want = frozenset(COLUMNS) if columns is None else frozenset(columns) | set(COLUMNS[:2])

    def need(*cols: str) -> bool:
        return not want.isdisjoint(cols)

    T = truth.shape[0]
    nperseg = ctx.nperseg
    filled = np.where(mask[:, :, None], np.nan_to_num(truth), 0.0)
    motion = need("rmse_motion_px", "energy_score_motion")
    filled_motion = remove_time_mean(filled, mask) if motion else None
    per_sample_aperture = keep_details or need(
        "aperture_corr", "aperture_corr_landmarks", "lsd_aperture_db", *_AV_COLUMNS
    )
    if per_sample_aperture:
        ap_ok = ctx.aperture_frames(mask)
        ap_truth = ctx.aperture(filled, mask)
    f_ap = psd_ap_truth = None
    if need("lsd_aperture_db") or keep_details:
        f_ap, psd_ap_truth = _aperture_spectrum(np.nan_to_num(ap_truth), ap_ok, ctx.fps, nperseg)
    if need("lsd_velocity_db") or keep_details:
        f_v, psd_v_truth = _velocity_spectrum(filled[None], mask, ctx.fps, nperseg)
    if need("kurtosis_gap"):
        k_truth = increment_kurtosis(filled, mask) if T >= 3 else math.nan
    max_lag = max(1, min(round(0.2 * ctx.fps), T // 4))
    rows, undefined = [], {}
    details: dict[str, Any] = {
        "freqs": f_ap,
        "aperture": {},
        "velocity": {},
        "pit": {},
        "frames": {},
        "pit_values": {},
    }
    scored_frames = int(mask.any(axis=1).sum())
    for name, smp in samples.items():
        notes: list[str] = []
        S = smp.shape[0]
        per: dict[str, list[float]] = {}
        chk = scores.checked(filled, smp, mask)  # checked once; the kernels trust it
        smp = chk.samples
        smp_motion = remove_time_mean(smp, mask) if motion else None
        # the metrics of each sample, all samples at once
        if need("rmse_px", "rmse_norm"):
            per["rmse_px"] = list(rmse_each(filled, smp, mask))
        if need("rmse_motion_px"):
            per["rmse_motion_px"] = list(rmse_each(filled_motion, smp_motion, mask))
        if need("lmd_px"):
            per["lmd_px"] = list(lmd_each(filled, smp, ctx.mouth_idx, mask))
        if need("lve_px2"):
            per["lve_px2"] = list(lip_vertex_error_each(filled, smp, ctx.mouth_idx, mask))
        if need("velocity_error_px"):
            per["velocity_error_px"] = (
                list(velocity_error_each(filled, smp, mask))
                if T >= 2 and step_mask(mask).any()
                else [math.nan] * S
            )
        if need("increment_kurtosis", "kurtosis_gap"):
            per["increment_kurtosis"] = (
                list(increment_kurtosis_each(np.where(mask[:, :, None], smp, 0.0), mask))
                if T >= 3
                else [math.nan] * S
            )
        aps = []
        if per_sample_aperture:
            offsets = need(*_AV_COLUMNS)  # one search gives the three
            for c in ("aperture_corr", "aperture_corr_landmarks", *_AV_COLUMNS):
                if c in want or (offsets and c in _AV_COLUMNS):
                    per[c] = []
            for s in smp:
                # a method's own aperture (every lip point, every frame), compared on the
                # frames where the truth's is defined; the truth's from the lip points it
                # measured
                own = ap_truth if name == "truth" else ctx.aperture(s)
                ap = np.where(ap_ok, own, np.nan)
                aps.append(ap)
                if "aperture_corr" in per:
                    per["aperture_corr"].append(series_correlation(ap_truth, ap))
                if "aperture_corr_landmarks" in per:
                    per["aperture_corr_landmarks"].append(
                        series_correlation(lm_open, ap) if lm_open is not None else math.nan
                    )
                if not offsets:
                    continue
                series = own  # the synthesized motion has every point on every frame
                try:
                    if not np.all(np.isfinite(series)):
                        raise InvalidSignalError("aperture undefined on some frames")
                    off = av_offset(series, ctx.env, ctx.fps, max_lag)
                    vals = (float(off.lag_frames), off.lag_ms, off.peak_correlation)
                except InvalidSignalError:
                    vals = (math.nan, math.nan, math.nan)
                for c, v in zip(_AV_COLUMNS, vals, strict=True):
                    per[c].append(v)
        out: dict[str, float] = {"samples": int(S), "scored_frames": scored_frames}
        for c, v in per.items():
            arr = np.asarray(v, dtype=np.float64)
            out[c] = math.nan if np.any(np.isnan(arr)) else float(arr.mean())
        if need("rmse_norm"):
            out["rmse_norm"] = out["rmse_px"] / ctx.width
        mine = frames[name] if frames is not None else {}
        per_frame = details["frames"][name] = {}
        if need("energy_score"):
            es = mine["es"] if "es" in mine else scores.energy_score(chk, None)
            per_frame["es"] = es
            out["energy_score"] = float(np.nanmean(es)) if np.isfinite(es).any() else math.nan
        if need("energy_score_motion"):
            # the truth's unscored samples 0, as the check would make them
            truth_motion = np.where(mask[:, :, None], filled_motion, 0.0)
            es = scores.energy_score(scores.Checked(truth_motion, smp_motion, mask), None)
            out["energy_score_motion"] = (
                float(np.nanmean(es)) if np.isfinite(es).any() else math.nan
            )
        if need("variogram_score"):
            if "vs" in mine:
                vs = mine["vs"]
            else:
                vs = scores.variogram_score(chk, None, points=ctx.vs_idx)
            per_frame["vs"] = vs
            out["variogram_score"] = float(np.nanmean(vs)) if np.isfinite(vs).any() else math.nan
        if need("coverage_50", "coverage_90"):
            if "cov_in" in mine:
                cov_in, cov_n = mine["cov_in"], mine["cov_n"]
            else:
                cov_in, cov_n = scores.coverage_counts(chk, None, COVERAGE_LEVELS)
            per_frame["cov_in"], per_frame["cov_n"] = cov_in, cov_n
            out["coverage_50"], out["coverage_90"] = scores.pooled_coverage(cov_in, cov_n)
        if need("pit_deviation"):
            if S > 1:
                pit = details["pit_values"][name] = scores.pit_values(chk, None, seed=ctx.seed)
                counts = scores.pit_histogram(pit)
                out["pit_deviation"] = scores.pit_deviation(counts)
                details["pit"][name] = counts
            else:
                out["pit_deviation"] = math.nan
        if need("lsd_aperture_db") or keep_details:
            _, psd_ap = _aperture_spectrum(
                np.nan_to_num(np.stack(aps))[:, :, None], ap_ok, ctx.fps, nperseg
            )
            out["lsd_aperture_db"] = scores.log_spectral_distance(psd_ap_truth, psd_ap)
        if need("lsd_velocity_db") or keep_details:
            _, psd_v = _velocity_spectrum(smp, mask, ctx.fps, nperseg)
            out["lsd_velocity_db"] = scores.log_spectral_distance(psd_v_truth, psd_v)
        if need("w1_velocity_px"):
            out["w1_velocity_px"] = scores.velocity_wasserstein(chk, None)
        if need("kurtosis_gap"):
            out["kurtosis_gap"] = abs(out["increment_kurtosis"] - k_truth)
        if need("diversity_px"):
            out["diversity_px"] = diversity(smp)
        if keep_details:
            details["aperture"][name] = psd_ap
            details["velocity"][name] = psd_v
            details["freqs_velocity"] = f_v
        out = {c: out[c] for c in COLUMNS if c in want}
        notes += [f"{c}: {_why(c)}" for c, v in out.items() if math.isnan(v)]
        rows.append({"method": name, **out})
        if notes:
            undefined[name] = notes
    return rows, undefined, details


_WHY = {
    "pit_deviation": "a point forecast (one sample) has no PIT histogram",
    "aperture_corr": "the lip aperture is constant, or fewer than 3 frames have every mouth "
    "point measured",
    "aperture_corr_landmarks": "no landmark truth (detector not installed or off, no face "
    "found), or a constant synthesized aperture",
    "lsd_aperture_db": "an aperture spectrum is zero or undefined (a constant aperture, or no "
    "run of measured frames as long as a Welch segment)",
    "lsd_velocity_db": "a velocity spectrum is zero or undefined (no motion, or no run of "
    "measured increments as long as a Welch segment)",
    "increment_kurtosis": "the points never move (or too few frames)",
    "kurtosis_gap": "the points never move (or too few frames)",
    "av_offset_frames": "the aperture is constant, or undefined on some frames (mouth points "
    "not measured there)",
}


def _why(column: str) -> str:
    key = "av_offset_frames" if column.startswith("av_") else column
    return _WHY.get(key, "undefined on these frames")


# --------------------------------------------------------------------------- the protocol
def fit_baselines(
    model: Any, train: TrainingSet, params: EvaluateParams = EvaluateParams()
) -> tuple[dict[str, Any], dict[str, str]]:
    """Fit every baseline of :data:`BASELINES` on the model's training sequences.

    Parameters
    ----------
    model : facedyn.synthesis.synthesizer.FaceModel
        Its shape basis gives the outputs ``y`` (eq. 2); its orders give SIPPY's order
        (``n_det + n_stoch``) and horizon.
    train : TrainingSet
    params : EvaluateParams
        ``cv_folds`` and ``sippy``.

    Returns
    -------
    fitted : dict of str to estimator
    skipped : dict of str to str
        Baselines that could not be fitted, and why (SIPPY not installed or failing).
    """
    if train.u is None:
        raise InvalidSignalError(
            "fit_baselines needs the training sequences' speech input (TrainingSet.u)."
        )
    ys = [
        model.shape.transform(_points(p, f"training points[{k}]"))
        for k, p in enumerate(train.points)
    ]
    us, groups, k = train.u, train.groups, params.cv_folds
    fitted: dict[str, Any] = {
        "mean_shape": MeanShapeBaseline(k).fit(us, ys, groups),
        "nearest_neighbour": NearestNeighbourBaseline(k).fit(us, ys, groups),
        "lagged_ridge": LaggedRidgeBaseline(n_folds=k).fit(us, ys, groups),
        "arx": ARXBaseline(n_folds=k).fit(us, ys, groups),
    }
    skipped: dict[str, str] = {}
    if not params.sippy:
        skipped["n4sid_sippy"] = "evaluate.sippy is false"
    else:
        try:
            import sippy_unipi  # noqa: F401
        except ImportError as exc:
            skipped["n4sid_sippy"] = (
                f"sippy_unipi is not importable ({exc}); make bench-install adds it"
            )
        else:
            sysd = model.system
            order = max(1, int(sysd.n_det_) + int(sysd.n_stoch_))
            horizon = int(getattr(sysd, "horizon_", None) or sysd.horizon or 10)
            try:
                fitted["n4sid_sippy"] = N4SIDBaseline(order, horizon).fit(us, ys, groups)
            except InvalidSignalError as exc:
                skipped["n4sid_sippy"] = str(exc)
    return fitted, skipped


def evaluate_split(
    model: Any,
    train: TrainingSet,
    test: TestPart,
    params: EvaluateParams = EvaluateParams(),
    seed: int = 0,
    n_mouth: int = 8,
    include_baselines: bool = True,
    baselines: tuple[dict[str, Any], dict[str, str]] | None = None,
    calibrated: bool = True,
) -> Evaluation:
    """Score the decoupled model and the baselines on the test part of a split.

    Parameters
    ----------
    model : facedyn.synthesis.synthesizer.FaceModel
        Fitted on the training frames only.
    train : TrainingSet
        The model's training sequences (``model.metadata["train_sequences"]``): the baselines
        are fitted on exactly these frames.
    test : TestPart
        Truth, scored samples, speech and bootstrap units of the test frames.
    params : EvaluateParams
        Samples per sampled method, cross-validation folds, SIPPY, variogram points.
    seed : int, default 0
        Seed of the sampled methods (the model's
        :class:`~facedyn.synthesis.synthesizer.Synthesizer` and
        the baselines' Gaussian noise) and of the PIT's randomisation.
    n_mouth : int, default 8
        Mouth points (:func:`~facedyn.evaluate.metrics.mouth_points` with the training motion).
    include_baselines : bool, default True
        False scores the model's three modes only (the sweep).
    baselines : (fitted, skipped), optional
        Baselines fitted by :func:`fit_baselines` on the same training set (a dataset fits
        them once for all its test clips); default: fitted here.

    Returns
    -------
    Evaluation

    Raises
    ------
    InvalidSignalError
        Shapes that do not match the model, or a test part with no measured sample.

    Notes
    -----
    Methods (:data:`METHODS`): the baselines (:data:`BASELINES`, each fitted on ``y``, the
    model's shape coordinates of eq. 2 of the training frames, and mapped back to points
    through the model's shape basis like the model's own output), each also as
    ``<name>_sampled`` (prediction + IID Gaussian noise of its out-of-fold residual
    covariance); ``deterministic`` / ``gaussian`` / ``full``, the synthesis modes of eq. 3
    with innovations 0, Gaussian of the innovation covariance, or ``D v`` with the ICA
    densities (eq. 10). Test ``u`` is ``Synthesizer.speech_input(test.audio, n_frames=T)``.
    """
    samples, fitted, skipped = _split_samples(
        model, train, test, params, seed, include_baselines, baselines, calibrated
    )
    ev = score_methods(samples, train, test, **_scoring_of(model, params, seed, n_mouth))
    return dataclasses.replace(ev, meta=_split_meta(ev.meta, model, train, fitted, skipped, seed))


def _scoring_of(model: Any, params: EvaluateParams, seed: int, n_mouth: int) -> dict[str, Any]:
    """The scoring's settings that come from the model: its frame rate and speech window."""
    return dict(
        fps=float(model.fps),
        window_ms=model.audio_params.window_ms,
        params=params,
        seed=seed,
        n_mouth=n_mouth,
    )


def _split_samples(
    model: Any,
    train: TrainingSet,
    test: TestPart,
    params: EvaluateParams,
    seed: int,
    include_baselines: bool,
    baselines: tuple[dict[str, Any], dict[str, str]] | None,
    calibrated: bool,
    methods: tuple[str, ...] = METHODS,
) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any], dict[str, str]]:
    """The motions :func:`evaluate_split` scores (those of ``methods``), the fitted
    baselines and the skipped ones."""
    from facedyn.synthesis.synthesizer import Synthesizer

    tep, mask, _ = _checked(model.n_points, train, test)
    S = int(params.samples)
    T = tep.shape[0]
    if include_baselines:
        fitted, skipped = baselines or fit_baselines(model, train, params)
        skipped = dict(skipped)
    else:
        fitted, skipped = {}, {"baselines": "include_baselines=False"}
    samples: dict[str, NDArray[np.float64]] = {}
    if "truth" in methods:
        samples["truth"] = np.where(mask[:, :, None], np.nan_to_num(tep), 0.0)[None]
    if fitted:
        test_u = Synthesizer(model, mode="deterministic").speech_input(test.audio, n_frames=T)
        samples.update(_baseline_samples(model, fitted, test_u, S, seed, skipped))
    for mode, ns in (("deterministic", 1), ("gaussian", S), ("full", S)):
        if mode not in methods:
            continue
        tra = Synthesizer(model, mode=mode, seed=seed, calibrated=calibrated).synthesize(
            test.audio, ns, n_frames=T
        )
        samples[mode] = np.asarray(tra.points, dtype=np.float64)
    return {m: samples[m] for m in methods if m in samples}, fitted, skipped


def split_table(
    model: Any,
    train: TrainingSet,
    test: TestPart,
    columns: tuple[str, ...],
    params: EvaluateParams = EvaluateParams(),
    seed: int = 0,
    n_mouth: int = 8,
    methods: tuple[str, ...] = MODES,
    calibrated: bool = True,
) -> pd.DataFrame:
    """Some columns of :func:`evaluate_split`'s table, for some of the model's modes.

    The same values as :func:`evaluate_split` gives them (the same motions and seeds),
    without what it computes besides: the other columns and methods, the units, the
    per-point errors and the calibration by frame. The sweep chooses on these.

    Parameters
    ----------
    model, train, test, params, seed, n_mouth, calibrated
        As in :func:`evaluate_split` (no baselines are fitted).
    columns : tuple of str
        Of :data:`COLUMNS`.
    methods : tuple of str, default :data:`MODES`
        The model's modes (and ``truth``) to score.

    Returns
    -------
    pandas.DataFrame
        ``method``, ``samples``, ``scored_frames`` and ``columns``, one row per method.
    """
    unknown = sorted(set(columns) - set(COLUMNS))
    bad = sorted(set(methods) - {"truth", *MODES})
    if unknown or bad:
        raise ValueError(
            f"split_table scores columns of COLUMNS and methods of {('truth', *MODES)}; "
            f"got unknown columns {unknown} and methods {bad}."
        )
    samples, _, _ = _split_samples(
        model, train, test, params, seed, False, None, calibrated, methods=methods
    )
    # not the units: the whole part only
    tep, mask, samples, ctx, lm, _ = _scoring_inputs(
        samples, train, test, start=0, **_scoring_of(model, params, seed, n_mouth)
    )
    rows, _, _ = _score_unit(tep, mask, samples, lm, ctx, columns=frozenset(columns))
    table = pd.DataFrame(rows, columns=["method", *(c for c in COLUMNS if c in rows[0])])
    for c in ("samples", "scored_frames"):
        table[c] = table[c].astype(np.int64)
    return table


def _training_points(train: TrainingSet) -> list[NDArray[np.float64]]:
    """The training points, checked (once per training set)."""
    if "points" not in train._scoring:
        train._scoring["points"] = [
            _points(p, f"training points[{k}]") for k, p in enumerate(train.points)
        ]
    return train._scoring["points"]


def _checked(
    n_points: int, train: TrainingSet, test: TestPart
) -> tuple[NDArray[np.float64], NDArray[np.bool_], list[NDArray[np.float64]]]:
    """Test points, scored samples and training points, checked against the model's points."""
    tep = np.asarray(test.points, dtype=np.float64)
    mask = np.asarray(test.mask, bool) & np.isfinite(tep).all(axis=2)
    if tep.shape[1] != n_points:
        raise InvalidSignalError(
            f"the model has {n_points} points but the test points have {tep.shape[1]}; "
            "select the model's point_ids from the tracks."
        )
    trp = _training_points(train)
    if any(p.shape[1] != n_points for p in trp):
        raise InvalidSignalError(
            f"the model has {n_points} points but the training points have "
            f"{sorted({p.shape[1] for p in trp})}."
        )
    if not mask.any():
        raise InvalidSignalError(
            "no test sample is measured (every sample is filled or outside the tracked "
            "segments); there is nothing to score on this clip."
        )
    return tep, mask, trp


def _baseline_samples(
    model: Any,
    fitted: dict[str, Any],
    test_u: NDArray[np.float64],
    S: int,
    seed: int,
    skipped: dict[str, str],
    offsets: dict[str, NDArray[np.float64]] | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Points of every fitted baseline and of its ``*_sampled`` version on the test input.

    ``offsets`` (baseline -> shape-coordinate offset) is added to each prediction (the
    observed-start protocol); ``skipped`` is updated with the baselines that diverge.
    """
    shape = model.shape
    out: dict[str, NDArray[np.float64]] = {}
    for k, name in enumerate(BASELINES):
        if name not in fitted:
            continue
        b = fitted[name]
        pred = b.predict(test_u)
        if not np.all(np.isfinite(pred)):
            skipped[name] = "its simulation of the test input diverged"
            skipped[f"{name}_sampled"] = skipped[name]
            continue
        if offsets is not None:
            pred = pred + offsets[name]
        out[name] = shape.inverse_transform(pred)[None]
        rng = np.random.default_rng([int(seed), k])
        ys_s = sample_gaussian(pred, b.residual_cov_, S, rng)
        out[f"{name}_sampled"] = np.stack([shape.inverse_transform(y) for y in ys_s])
    for name in BASELINES if fitted else ():
        if name in skipped and f"{name}_sampled" not in skipped:
            skipped[f"{name}_sampled"] = skipped[name]
    return out


def _split_meta(
    meta: dict, model: Any, train: TrainingSet, fitted: dict, skipped: dict, seed: int
) -> dict:
    """The scoring metadata plus what the split adds: training, seeds, orders, baselines."""
    return {
        **meta,
        "n_train": train.n_frames,
        "n_train_sequences": len(train.points),
        "seeds": {
            "gaussian": int(seed),
            "full": int(seed),
            **{f"{b}_sampled": [int(seed), k] for k, b in enumerate(BASELINES)},
        },
        "orders": {"n_det": int(model.system.n_det_), "n_stoch": int(model.system.n_stoch_)},
        "skipped": skipped,
        "baselines": {k: baseline_info(k, b) for k, b in fitted.items()},
        "facedyn_version": __version__,
    }


def _mouth_choice(
    train: TrainingSet, n_mouth: int, vs_n: int | None
) -> tuple[NDArray[np.intp], NDArray[np.intp] | None, float]:
    """Mouth points, variogram points and mouth width chosen on the (checked) training
    points; the same for every test clip of a training set and both protocols, so they are
    kept on the set."""
    key = ("mouth", n_mouth, vs_n)
    if key not in train._scoring:
        allp = np.concatenate(_training_points(train))
        mean = allp.mean(axis=0)
        mouth_idx = mouth_points(mean, n_mouth, train_points=allp)
        vs_idx = None if vs_n is None else mouth_points(mean, vs_n, train_points=allp)
        train._scoring[key] = (mouth_idx, vs_idx, mouth_width(mean, mouth_idx))
    mouth_idx, vs_idx, width = train._scoring[key]
    return mouth_idx.copy(), None if vs_idx is None else vs_idx.copy(), width


def _scoring_inputs(
    samples: dict[str, NDArray[np.float64]],
    train_points: list[NDArray[np.float64]] | TrainingSet,
    test: TestPart,
    *,
    fps: float,
    window_ms: float,
    params: EvaluateParams,
    seed: int,
    n_mouth: int,
    start: int,
) -> tuple[NDArray, NDArray, dict[str, NDArray], _Context, NDArray | None, list]:
    """What :func:`score_methods` scores, checked: the truth and mask of the scored frames,
    the motions cut to them, the scoring context, the landmark opening and the units."""
    n_points = int(np.shape(test.points)[1])
    if not isinstance(train_points, TrainingSet):
        train_points = TrainingSet(u=None, points=train_points, groups=[0] * len(train_points))
    tep_all, mask_all, _ = _checked(n_points, train_points, test)
    T_all = tep_all.shape[0]
    start = int(start)
    if not 0 <= start < T_all:
        raise InvalidSignalError(f"start {start} is outside the {T_all} test frames.")
    tep, mask = tep_all[start:], mask_all[start:]
    if not mask.any():
        raise InvalidSignalError(
            f"no test sample after frame {start} is measured; there is nothing to score."
        )
    samples = {k: np.asarray(v, dtype=np.float64)[:, start:] for k, v in samples.items()}
    for k, v in samples.items():
        if v.ndim != 4 or v.shape[1:] != tep.shape:
            raise InvalidSignalError(
                f"the motion of {k!r} has shape {v.shape}; give (n_samples, {T_all}, "
                f"{n_points}, 2) like the test points."
            )
    fps = float(fps)
    T = tep.shape[0]
    vs_n = params.variogram_points
    vs_n = int(vs_n) if vs_n is not None and vs_n < n_points else None
    mouth_idx, vs_idx, width = _mouth_choice(train_points, min(n_mouth, n_points), vs_n)
    env = audio_envelope(test.audio, fps, T_all, window_ms)[start:]
    lips = None
    if test.lips is not None:
        lips = (np.asarray(test.lips[0], np.intp), np.asarray(test.lips[1], np.intp))
    units = [(max(a, start) - start, b - start) for a, b in test.units if b > start]
    # one Welch segment length for the whole part and every unit, so their spectra compare
    shortest = min([b - a for a, b in units] or [T])
    ctx = _Context(
        mouth_idx, vs_idx, width, env, fps, int(seed), lips, scores.welch_length(fps, shortest)
    )
    lm = None
    if test.landmark_opening is not None:
        lm = np.asarray(test.landmark_opening, float)[start:]
    return tep, mask, samples, ctx, lm, units


def score_methods(
    samples: dict[str, NDArray[np.float64]],
    train_points: list[NDArray[np.float64]] | TrainingSet,
    test: TestPart,
    *,
    fps: float,
    window_ms: float = 40.0,
    params: EvaluateParams = EvaluateParams(),
    seed: int = 0,
    n_mouth: int = 8,
    start: int = 0,
    score_units: bool = True,
) -> Evaluation:
    """Score the motions of any methods against the truth of a test part (every column).

    The scoring half of :func:`evaluate_split` (which makes the model's and the baselines'
    motions and calls this), open to motions made any other way (e.g. the sanity tests'
    constant shape and other sentences).

    Parameters
    ----------
    samples : dict of str to ndarray of shape (S, T, l, 2)
        Motions of each method over the test part's ``T`` frames (``S = 1``: a point
        forecast); a method called ``truth`` is the truth scored against itself (its
        aperture is taken from the lip points the tracker measured).
    train_points : list of ndarray of shape (T_k, l, 2), or TrainingSet
        Training points (they choose the mouth points, the variogram points and the mouth
        width); a :class:`TrainingSet` keeps that choice for the next call.
    test : TestPart
    fps : float
    window_ms : float, default 40.0
        Window of the audio envelope of the AV offset (the model's speech window).
    params : EvaluateParams
        ``variogram_points``.
    seed : int, default 0
        Of the PIT's randomisation.
    n_mouth : int, default 8
    start : int, default 0
        Score frames ``start ..`` only (the observed-start protocol scores the frames after
        the observed window); units are cut to them, units left empty are dropped.
    score_units : bool, default True
        False leaves ``units`` of the result empty (its columns only): each bootstrap unit
        is scored again on its own frames, and a caller that keeps only the table does not
        need them. The table and ``meta`` are the same either way.

    Returns
    -------
    Evaluation
        ``synth`` and ``per_point_error`` cover the scored frames; ``meta`` holds the scoring
        facts and ``coverage_by_frame`` / ``pit_by_frame`` of the sampled methods.
    """
    tep, mask, samples, ctx, lm, units = _scoring_inputs(
        samples,
        train_points,
        test,
        fps=fps,
        window_ms=window_ms,
        params=params,
        seed=seed,
        n_mouth=n_mouth,
        start=start,
    )
    start, fps, T = int(start), float(fps), tep.shape[0]
    mouth_idx, vs_idx, width, lips = ctx.mouth_idx, ctx.vs_idx, ctx.width, ctx.lips
    env = ctx.env
    rows, undefined, details = _score_unit(tep, mask, samples, lm, ctx, keep_details=True)
    table = pd.DataFrame(rows, columns=["method", *COLUMNS])
    unit_rows = []
    for u, (a, b) in enumerate(units if score_units else ()):
        m = mask[a:b]
        if not m.any():
            continue
        if (a, b) == (0, T):
            # one unit of every scored frame (a split into clips): the same inputs as the
            # part's, so the same rows (the scoring is deterministic, its PIT seeded)
            r = rows
        else:
            sub = {k: v[:, a:b] for k, v in samples.items()}
            uctx = dataclasses.replace(ctx, env=env[a:b])
            sliced = {
                k: {c: v[..., a:b] for c, v in got.items()} for k, got in details["frames"].items()
            }
            r, _, _ = _score_unit(
                tep[a:b], m, sub, None if lm is None else lm[a:b], uctx, frames=sliced
            )
        unit_rows += [{"unit": u, "start": a + start, "stop": b + start, **row} for row in r]
    units_df = pd.DataFrame(unit_rows, columns=["unit", "start", "stop", "method", *COLUMNS])
    for frame in (table, units_df):
        for c in ("samples", "scored_frames"):
            frame[c] = frame[c].astype(np.int64)

    truth_filled = np.where(mask[:, :, None], np.nan_to_num(tep), 0.0)
    ppe, synth = {}, {}
    for name, smp in samples.items():
        err = np.linalg.norm(smp - truth_filled[None], axis=3).mean(axis=0)
        ppe[name] = np.where(mask, err, np.nan)
        synth[name] = np.where(mask[:, :, None], tep, np.nan) if name == "truth" else smp[0].copy()
    in_segment = np.isfinite(tep).all(axis=2).any(axis=1)
    S = int(params.samples)
    meta = {
        "mouth_idx": [int(i) for i in mouth_idx],
        "lip_points": None
        if lips is None
        else {"upper": [int(i) for i in lips[0]], "lower": [int(i) for i in lips[1]]},
        "variogram_points": None if vs_idx is None else [int(i) for i in vs_idx],
        "mouth_width_px": width,
        "fps": fps,
        "n_test": int(T),
        "scored_from": start,
        "scored_samples": int(mask.sum()),
        "excluded": {
            "frames_outside_segments": int((~in_segment).sum()),
            "filled_samples": int((in_segment[:, None] & ~mask).sum()),
            "samples_in_segments": int(in_segment.sum() * mask.shape[1]),
        },
        "units": [[int(a + start), int(b + start)] for a, b in units],
        "samples": S,
        "seed": int(seed),
        "undefined": undefined,
        "landmark_truth_frames": 0 if lm is None else int(np.isfinite(lm).sum()),
        **_by_frame(mask, samples, details["frames"], details["pit_values"]),
    }
    spectra = {
        "freqs": details["freqs"],
        "freqs_velocity": details.get("freqs_velocity", details["freqs"]),
        "aperture": details["aperture"],
        "velocity": details["velocity"],
    }
    return Evaluation(
        table=table,
        units=units_df,
        per_point_error=ppe,
        synth=synth,
        pit=details["pit"],
        spectra=spectra,
        meta=meta,
    )


#: Parts of the frames of the PIT histograms by frame index (``meta["pit_by_frame"]``).
PIT_PARTS = 3


def _by_frame(
    mask: NDArray,
    samples: dict[str, NDArray],
    frames: dict[str, dict[str, NDArray]],
    pit_values: dict[str, NDArray],
) -> dict:
    """Calibration by frame index of the sampled methods (``S > 1``): the coverage of every
    frame (``meta["coverage_by_frame"]``: ``scored`` coordinates per frame and, per level,
    method -> coverage per frame, null where nothing is scored) and PIT histograms of the
    thirds of the frames (``meta["pit_by_frame"]``: ``edges`` and method -> counts of
    shape (PIT_PARTS, PIT_BINS), which add up to the overall histogram). From the coverage
    counts (``frames``) and PIT values that :func:`_score_unit` made for the whole part: what
    :func:`~facedyn.evaluate.scores.coverage_by_frame` and
    :func:`~facedyn.evaluate.scores.pit_by_frame` (the same seed) give."""
    cov: dict[str, Any] = {"scored": None, "coverage_50": {}, "coverage_90": {}}
    pit: dict[str, Any] = {"edges": None, "counts": {}}
    for name, smp in samples.items():
        if smp.shape[0] < 2:
            continue
        inside, n = frames[name]["cov_in"], frames[name]["cov_n"]
        for k, level in enumerate(round(100 * q) for q in COVERAGE_LEVELS):
            cov[f"coverage_{level}"][name] = scores.frame_coverage(inside[k], n)
            cov["scored"] = n
        counts, edges = scores.pit_parts(pit_values[name], mask, PIT_PARTS)
        pit["counts"][name] = counts
        pit["edges"] = edges
    return {"coverage_by_frame": cov, "pit_by_frame": pit}


#: Seconds at the start of each test clip that the observed-start protocol observes.
OBSERVED_SECONDS = 0.2


def evaluate_observed(
    model: Any,
    train: TrainingSet,
    test: TestPart,
    params: EvaluateParams = EvaluateParams(),
    seed: int = 0,
    n_mouth: int = 8,
    include_baselines: bool = True,
    baselines: tuple[dict[str, Any], dict[str, str]] | None = None,
    observed_seconds: float = OBSERVED_SECONDS,
    calibrated: bool = True,
    score_units: bool = True,
) -> Evaluation:
    """The observed-start protocol: the first ``observed_seconds`` of the test part are seen.

    Every method gets the same observed frames (``n0 = round(observed_seconds * fps)``):
    the model's filter (:func:`facedyn.synthesis.observe.estimate_start`) estimates its states and
    the
    clip's offset from them and predicts the rest from the speech alone (deterministic:
    innovations 0; ``gaussian`` / ``full``: drawn as the model does, the same streams as
    :class:`~facedyn.synthesis.synthesizer.Synthesizer`); each baseline adds to its prediction the
    mean
    of its residuals on the observed frames (in shape coordinates). Both protocols are
    scored on the frames after the observed window only, so their rows compare.

    Parameters
    ----------
    model, train, test, params, seed, n_mouth, include_baselines, baselines
        As in :func:`evaluate_split`.
    observed_seconds : float, default 0.2
    calibrated : bool, default True
        The sampled modes' starts (:class:`~facedyn.synthesis.synthesizer.Synthesizer`).
    score_units : bool, default True
        False: ``units`` holds its columns only (:func:`score_methods`); the workflow keeps
        the table alone.

    Returns
    -------
    Evaluation
        ``table`` and ``units`` have a first column ``protocol`` (``cold``: as
        :func:`evaluate_split`, ``observed``) before ``method``; ``synth`` and
        ``per_point_error`` are the observed protocol's on the scored frames; ``meta`` adds
        ``n_observed`` and the model's estimated ``offset`` (shape coordinates).

    Raises
    ------
    InvalidSignalError
        As :func:`evaluate_split`, or a test part no longer than its observed window.
    """
    from facedyn.synthesis.observe import estimate_start, masked_shape_coordinates, observed_start_y
    from facedyn.synthesis.synthesizer import Synthesizer

    tep, mask, _ = _checked(model.n_points, train, test)
    S, T, fps = int(params.samples), tep.shape[0], float(model.fps)
    n0 = round(float(observed_seconds) * fps)
    if not 1 <= n0 < T:
        raise InvalidSignalError(
            f"the observed window of {observed_seconds:g} s is {n0} frames but the test part "
            f"has {T}; it must leave frames to predict."
        )
    y_obs = masked_shape_coordinates(model.shape, tep[:n0], mask[:n0])
    if not np.isfinite(y_obs).all(axis=1).any():
        raise InvalidSignalError(
            f"no frame of the first {n0} has half of its points measured; the start of this "
            "clip cannot be observed."
        )
    test_u = Synthesizer(model, mode="deterministic").speech_input(test.audio, n_frames=T)
    if include_baselines:
        fitted, skipped = baselines or fit_baselines(model, train, params)
        skipped = dict(skipped)
    else:
        fitted, skipped = {}, {"baselines": "include_baselines=False"}
    truth = {"truth": np.where(mask[:, :, None], np.nan_to_num(tep), 0.0)[None]}
    cold = dict(truth, **_baseline_samples(model, fitted, test_u, S, seed, skipped))
    ok = np.isfinite(y_obs).all(axis=1)
    offsets = {}
    for name, b in fitted.items():
        pred = b.predict(test_u)[:n0]
        offsets[name] = np.mean(y_obs[ok] - pred[ok], axis=0)
    observed = dict(truth, **_baseline_samples(model, fitted, test_u, S, seed, {}, offsets))
    start = estimate_start(model.system, test_u, y_obs, ok)
    shape, ica = model.shape, model.ica
    for mode, ns in (("deterministic", 1), ("gaussian", S), ("full", S)):
        cold[mode] = np.asarray(
            Synthesizer(model, mode=mode, seed=seed, calibrated=calibrated)
            .synthesize(test.audio, ns, n_frames=T)
            .points
        )
        runs = []
        for i in range(ns):
            e = None
            if mode != "deterministic":
                rng = np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(i + 1)[i])
                draw = ica.sample_innovations if mode == "full" else ica.gaussian_sample_innovations
                e = draw(T - n0, rng)
            runs.append(shape.inverse_transform(observed_start_y(model.system, test_u, start, e)))
        observed[mode] = np.stack(runs)
    kw = _scoring_of(model, params, seed, n_mouth)
    evs = {
        name: score_methods(
            {m: smp[m] for m in METHODS if m in smp},
            train,
            test,
            start=n0,
            score_units=score_units,
            **kw,
        )
        for name, smp in (("cold", cold), ("observed", observed))
    }
    table = pd.concat([e.table.assign(protocol=k) for k, e in evs.items()], ignore_index=True)[
        ["protocol", "method", *COLUMNS]
    ]
    units = pd.concat([e.units.assign(protocol=k) for k, e in evs.items()], ignore_index=True)
    units = units[["protocol", "unit", "start", "stop", "method", *COLUMNS]]
    obs = evs["observed"]
    meta = _split_meta(obs.meta, model, train, fitted, skipped, seed)
    meta.update(
        protocols=["cold", "observed"],
        n_observed=int(n0),
        observed_seconds=float(observed_seconds),
        offset=start.offset,
        baseline_offsets=offsets,
        undefined={k: e.meta["undefined"] for k, e in evs.items()},
    )
    return dataclasses.replace(obs, table=table, units=units, meta=meta)
