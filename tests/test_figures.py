"""Tests of facedyn.figures: files written, reproducible bytes, what is drawn, bad inputs."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.patches import Rectangle
from matplotlib.quiver import Quiver

from facedyn.errors import InvalidSignalError, NotFittedError
from facedyn.figures import _style
from facedyn.figures import speech as fig_speech
from facedyn.figures import tracking as fig_tracking
from facedyn.figures.evaluate import (
    plot_metrics_bars,
    plot_pit_histograms,
    plot_score_differences,
    plot_spectra,
)
from facedyn.figures.identify import plot_innovation_histograms, typical_component
from facedyn.figures.sweep import plot_sweep_heatmap
from facedyn.figures.synthesis import plot_error_field, plot_filmstrip, plot_point_error_trace
from facedyn.identify.ica import DynamicICA
from facedyn.render.texture import triangulate

H, W, L, T = 120, 160, 200, 30


# --------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ica() -> DynamicICA:
    """Five sources of clearly different kurtosis (Laplace, t5, exponential, uniform, normal)."""
    rng = np.random.default_rng(20040511)
    n = 2000
    S = np.column_stack(
        [
            rng.laplace(size=n),
            rng.standard_t(6, size=n),
            rng.exponential(size=n) - 1.0,
            rng.uniform(-1, 1, size=n),
            rng.normal(size=n),
        ]
    )
    A = rng.normal(size=(5, 5)) + 3 * np.eye(5)
    return DynamicICA(random_state=0).fit(S @ A.T)


@pytest.fixture
def image(rng) -> np.ndarray:
    return rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)


@pytest.fixture
def points(rng) -> tuple[np.ndarray, np.ndarray]:
    truth = np.column_stack([rng.uniform(40, 120, L), rng.uniform(30, 90, L)])
    synth = truth + rng.normal(scale=1.5, size=(L, 2))
    return truth, synth


@pytest.fixture
def film(rng) -> dict:
    base = np.column_stack([rng.uniform(50, 110, 30), rng.uniform(40, 80, 30)])
    P = base[None] + np.cumsum(rng.normal(scale=0.2, size=(T, 30, 2)), axis=0)
    frames = [rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8) for _ in range(T)]
    rate = 8000
    wave = (0.5 * np.sin(np.arange(int(rate * T / 25)) * 0.05)).astype(np.float32)
    return {
        "waveform": wave,
        "rate": rate,
        "fps": 25.0,
        "synth_points": P,
        "rendered_frames": frames,
        "actual_frames": frames[::-1],
        "frame_indices": [3, 12, 25],
        "triangles": triangulate(base),
        "actual_points": P + 0.5,
    }


@pytest.fixture
def metrics_table() -> pd.DataFrame:
    return pd.DataFrame(
        {"rmse_px": [2.1, 2.4, 3.3], "aperture_corr": [0.71, 0.69, np.nan]},
        index=["full", "deterministic", "mean shape"],
    )


@pytest.fixture
def sweep_table() -> pd.DataFrame:
    rows = [
        {"u_dim": u, "n_det": nd, "n_stoch": ns, "rmse_px": 2 + (nd - 3) ** 2 + 0.1 * ns + u}
        for u in (2, 4)
        for nd in range(1, 6)
        for ns in range(0, 4)
    ]
    return pd.DataFrame(rows)


@pytest.fixture
def capture(monkeypatch):
    """Replace save_figure by a recorder; yields the list of captured figures."""
    figs: list = []
    record = lambda fig, path: figs.append(fig)  # noqa: E731
    # the paper's figures save through _style._save, the quality-control ones call save_figure
    monkeypatch.setattr(_style, "save_figure", record)
    for module in (fig_speech, fig_tracking):
        monkeypatch.setattr(module, "save_figure", record)
    yield figs


def _calls(ica, image, points, film, metrics_table, sweep_table):
    truth, synth = points
    return {
        "hist": lambda p: plot_innovation_histograms(ica, p),
        "field": lambda p: plot_error_field(image, truth, synth, p, frame_index=7, scale=2.0),
        "trace": lambda p: plot_point_error_trace(
            np.abs(synth - truth)[:, 0], 25.0, p, point_index=4, others={"gauss": truth[:, 0]}
        ),
        "film": lambda p: plot_filmstrip(path=p, **film),
        "bars": lambda p: plot_metrics_bars(metrics_table, p),
        "sweep": lambda p: plot_sweep_heatmap(sweep_table, p, chosen=(3, 1), facet="u_dim"),
        "pit": lambda p: plot_pit_histograms({"full": np.arange(10) + 3}, p),
        "spectra": lambda p: plot_spectra(
            {"aperture": np.arange(9.0), "velocity": np.arange(9.0)},
            {k: {"truth": 1 / (1 + np.arange(9.0))} for k in ("aperture", "velocity")},
            p,
        ),
        "scores": lambda p: plot_score_differences(_comparison_table(), p),
    }


# --------------------------------------------------------------------------------------
# files and reproducibility
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kind", ["hist", "field", "trace", "film", "bars", "sweep", "pit", "spectra", "scores"]
)
def test_writes_png_and_svg_reproducibly(
    kind, tmp_path, ica, image, points, film, metrics_table, sweep_table
):
    draw = _calls(ica, image, points, film, metrics_table, sweep_table)[kind]
    for suffix, magic in (("png", b"\x89PNG\r\n\x1a\n"), ("svg", b"<?xml")):
        a, b = tmp_path / f"a.{suffix}", tmp_path / f"sub/b.{suffix}"
        draw(a)
        draw(b)
        data = a.read_bytes()
        assert data.startswith(magic) and len(data) > 2000
        assert data == b.read_bytes(), f"{kind}.{suffix} differs between two identical writes"
    assert sorted(p.name for p in tmp_path.rglob("*")) == [
        "a.png",
        "a.svg",
        "b.png",
        "b.svg",
        "sub",
    ]
    assert not plt.get_fignums(), "figures must be closed after saving"


# --------------------------------------------------------------------------------------
# Fig. 1
# --------------------------------------------------------------------------------------
def test_typical_component_is_median_abs_kurtosis(ica):
    k_abs = np.abs(ica.kurtosis_)
    assert np.unique(np.round(k_abs, 6)).size == 5  # the five sources are distinguishable
    c = typical_component(ica)
    assert k_abs[c] == np.median(k_abs)
    assert 0 < c < 4  # neither the most nor the least non-Gaussian (sorted by |kurtosis|)


def test_typical_component_even_k_is_lower_median():
    class Fake:
        sources_ = np.random.default_rng(0).normal(size=(50, 4))
        kurtosis_ = np.array([5.0, -3.0, 0.5, 1.0])

    assert typical_component(Fake()) == 3  # |k| sorted: 0.5, 1.0, 3.0, 5.0 -> lower median 1.0


def test_histogram_default_component_is_typical(tmp_path, ica):
    c = typical_component(ica)
    plot_innovation_histograms(ica, tmp_path / "default.svg")
    plot_innovation_histograms(ica, tmp_path / "explicit.svg", component=c)
    plot_innovation_histograms(ica, tmp_path / "first.svg", component=0)
    default = (tmp_path / "default.svg").read_bytes()
    assert default == (tmp_path / "explicit.svg").read_bytes()
    assert default != (tmp_path / "first.svg").read_bytes()
    text = default.decode()
    assert f"excess kurtosis {ica.kurtosis_[c]:+.2f}" in text  # text is kept as SVG comments


def test_histogram_panels_are_densities_with_matching_gaussian(ica, capture):
    plot_innovation_histograms(ica, "unused.png", component=1)
    (fig,) = capture
    k = ica.n_components_
    assert len(fig.axes) == 1 + k
    big = fig.axes[0]
    s = ica.sources_[:, 1]
    steps = [p for p in big.patches if hasattr(p, "get_data")]
    data = steps[0].get_data()
    values, edges = data.values, data.edges
    np.testing.assert_allclose(np.sum(values * np.diff(edges)), 1.0, rtol=1e-9)
    np.testing.assert_allclose(edges, ica.densities_[1]["bin_edges"])
    xs, g = big.lines[0].get_data()
    peak = 1.0 / (s.std() * np.sqrt(2 * np.pi))
    np.testing.assert_allclose(g.max(), peak, rtol=1e-3)
    np.testing.assert_allclose(xs[np.argmax(g)], s.mean(), atol=0.05)


def test_histogram_errors(ica):
    with pytest.raises(NotFittedError, match="fit the DynamicICA"):
        plot_innovation_histograms(DynamicICA(), "x.png")
    with pytest.raises(InvalidSignalError, match=r"component=5 must be an integer in \[0, 4\]"):
        plot_innovation_histograms(ica, "x.png", component=5)
    with pytest.raises(InvalidSignalError, match=r"component=1.5 must be an integer in \[0, 4\]"):
        plot_innovation_histograms(ica, "x.png", component=1.5)


# --------------------------------------------------------------------------------------
# Fig. 3
# --------------------------------------------------------------------------------------
def test_error_field_arrows_point_from_truth_to_synthesis(image, points, capture):
    truth, synth = points
    assert truth.shape == (200, 2)
    plot_error_field(image, truth, synth, "unused.png", frame_index=11, scale=3.0)
    (fig,) = capture
    ax = fig.axes[0]
    (q,) = [c for c in ax.collections if isinstance(c, Quiver)]
    np.testing.assert_allclose(q.get_offsets(), truth)
    np.testing.assert_allclose(np.column_stack([q.U, q.V]), 3.0 * (synth - truth))
    mag = np.linalg.norm(synth - truth, axis=1)
    np.testing.assert_allclose(q.get_array(), mag)
    rms = np.sqrt(np.mean(mag**2))
    assert f"RMS error {rms:.2f} px" in ax.get_title() and "frame 11" in ax.get_title()
    # the crop keeps every point and arrow tip inside the view, in image coordinates (y down)
    x0, x1 = ax.get_xlim()
    y_bottom, y_top = ax.get_ylim()
    assert y_bottom > y_top
    tips = truth + 3.0 * (synth - truth)
    for p in (truth, tips):
        assert np.all((p[:, 0] > x0) & (p[:, 0] < x1) & (p[:, 1] > y_top) & (p[:, 1] < y_bottom))
    assert fig.axes[1].get_ylabel() == "error magnitude (px)"


def test_error_field_accepts_grey_image(image, points, capture):
    truth, synth = points
    grey = image[..., 0]
    plot_error_field(grey, truth, synth, "unused.png", frame_index=0)
    (fig,) = capture
    ax = fig.axes[0]
    # the grey frame is drawn as it is, in grey levels 0..255, at its pixel coordinates
    (im,) = ax.images
    x0, x1, y1, y0 = (round(v + 0.5) for v in im.get_extent())
    np.testing.assert_array_equal(im.get_array(), grey[y0:y1, x0:x1])
    assert im.get_cmap().name == "gray" and im.get_clim() == (0, 255)
    assert 0 <= x0 < truth[:, 0].min() and truth[:, 0].max() < x1 <= W
    assert 0 <= y0 < truth[:, 1].min() and truth[:, 1].max() < y1 <= H
    # one arrow per point, from the data to the synthesis (scale 1)
    (q,) = [c for c in ax.collections if isinstance(c, Quiver)]
    np.testing.assert_allclose(q.get_offsets(), truth)
    np.testing.assert_allclose(np.column_stack([q.U, q.V]), synth - truth)
    assert "frame 0" in ax.get_title()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"truth_points": np.zeros((5, 3))}, r"truth_points must have shape \(n_points, 2\)"),
        ({"synth_points": np.zeros((4, 2))}, "synth_points has 4 points but the other"),
        ({"synth_points": np.full((5, 2), np.nan)}, "synth_points .* contains NaN/Inf"),
        ({"image": np.zeros((10, 10, 2), np.uint8)}, r"image must be a uint8 image"),
        ({"scale": 0.0}, "scale=0.0 must be a positive"),
        ({"frame_index": -1}, "frame_index=-1 must be an integer >= 0"),
    ],
)
def test_error_field_errors(kwargs, message):
    args = {
        "image": np.zeros((20, 20, 3), np.uint8),
        "truth_points": np.ones((5, 2)),
        "synth_points": np.ones((5, 2)) * 2,
        "path": "never.png",
        "frame_index": 0,
    } | kwargs
    with pytest.raises(InvalidSignalError, match=message):
        plot_error_field(**args)


def test_point_error_trace_time_axis_and_baselines(capture):
    e = np.linspace(1.0, 2.0, 50)
    plot_point_error_trace(e, 25.0, "u.png", point_index=3, others={"gaussian": 2 * e})
    (fig,) = capture
    ax = fig.axes[0]
    (l1, l2) = ax.lines
    np.testing.assert_allclose(l1.get_xdata(), np.arange(50) / 25.0)
    np.testing.assert_allclose(l1.get_ydata(), e)
    np.testing.assert_allclose(l2.get_ydata(), 2 * e)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["full model (mean 1.50 px)", "gaussian (mean 3.00 px)"]
    assert ax.get_xlabel() == "time (s)" and ax.get_ylabel() == "error (px)"
    assert l1.get_color() != l2.get_color()


def test_point_error_trace_errors():
    with pytest.raises(
        InvalidSignalError, match=r"errors must have shape \(n_samples,\).*average the channels"
    ):
        plot_point_error_trace(np.ones((5, 2)), 25, "x.png", 0)
    with pytest.raises(InvalidSignalError, match=r"others\['b'\] has 4 samples"):
        plot_point_error_trace(np.ones(5), 25, "x.png", 0, others={"b": np.ones(4)})
    with pytest.raises(InvalidSignalError, match="fps=0 must be a positive"):
        plot_point_error_trace(np.ones(5), 0, "x.png", 0)


# --------------------------------------------------------------------------------------
# Fig. 4
# --------------------------------------------------------------------------------------
def test_filmstrip_layout_and_crop(film, capture):
    plot_filmstrip(path="u.png", **film)
    (fig,) = capture
    n = len(film["frame_indices"])
    assert len(fig.axes) == 1 + 3 * n
    wave_ax = fig.axes[0]
    marked = sorted(ln.get_xdata()[0] for ln in wave_ax.lines[1:])
    np.testing.assert_allclose(marked, np.array(film["frame_indices"]) / film["fps"])
    P = film["synth_points"]
    for j, fi in enumerate(film["frame_indices"]):
        ax_p, ax_r, ax_a = fig.axes[1 + 3 * j : 4 + 3 * j]
        x0, x1 = ax_p.get_xlim()
        yb, yt = ax_p.get_ylim()
        pts = P[fi]
        assert np.all((pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > yt) & (pts[:, 1] < yb))
        assert (x1 - x0) < W and (yb - yt) < H  # cropped to the face region
        for a in (ax_r, ax_a):
            assert a.get_xlim() == (x0, x1) and a.get_ylim() == (yb, yt)
        # row 3 shows the rendered frame, row 4 the actual frame, at the crop
        xi0, yi0 = int(x0 + 0.5), int(yt + 0.5)
        shown = ax_a.images[0].get_array()
        np.testing.assert_array_equal(shown[0, 0], film["actual_frames"][fi][yi0, xi0])
        shown = ax_r.images[0].get_array()
        np.testing.assert_array_equal(shown[0, 0], film["rendered_frames"][fi][yi0, xi0])
        assert f"frame {fi}" in ax_p.get_title()


def test_filmstrip_positional_frames_equal_indexed(tmp_path, film):
    plot_filmstrip(path=tmp_path / "all.svg", **film)
    short = dict(film)
    short["rendered_frames"] = [film["rendered_frames"][i] for i in film["frame_indices"]]
    short["actual_frames"] = [film["actual_frames"][i] for i in film["frame_indices"]]
    plot_filmstrip(path=tmp_path / "short.svg", **short)
    assert (tmp_path / "all.svg").read_bytes() == (tmp_path / "short.svg").read_bytes()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"synth_points": np.zeros((T, 30))}, r"synth_points must have shape \(n_frames"),
        (
            {"frame_indices": [3, T]},
            rf"frame_indices\[1\]={T} must be an integer in \[0, {T - 1}\]",
        ),
        ({"frame_indices": []}, "frame_indices is empty"),
        ({"triangles": np.array([[0, 1, 30]])}, "triangles index points 0..30 but synth_points"),
        ({"triangles": np.zeros((4, 2), int)}, r"triangles must be an integer array of shape"),
        ({"rendered_frames": [np.zeros((H, W, 3), np.uint8)] * 2}, "rendered_frames has 2"),
        ({"actual_points": np.zeros((T, 29, 2))}, "actual_points has shape"),
        (
            {"waveform": np.zeros((100, 2))},
            r"waveform must have shape \(n_samples,\).*average the channels",
        ),
        ({"rate": -1}, "rate=-1 must be a positive"),
    ],
)
def test_filmstrip_errors(film, change, message):
    with pytest.raises(InvalidSignalError, match=message):
        plot_filmstrip(path="never.png", **(film | change))


def test_filmstrip_frame_sizes_must_agree(film):
    frames = list(film["actual_frames"])
    frames[12] = np.zeros((H + 2, W, 3), np.uint8)
    with pytest.raises(InvalidSignalError, match="same \\(height, width\\)"):
        plot_filmstrip(path="never.png", **(film | {"actual_frames": frames}))


# --------------------------------------------------------------------------------------
# evaluation figures
# --------------------------------------------------------------------------------------
def test_metrics_bars_heights_and_labels(metrics_table, capture):
    plot_metrics_bars(metrics_table, "u.png")
    (fig,) = capture
    ax1, ax2 = fig.axes
    np.testing.assert_allclose([b.get_height() for b in ax1.patches], [2.1, 2.4, 3.3])
    assert [t.get_text() for t in ax1.get_xticklabels()] == list(metrics_table.index)
    assert [t.get_text() for t in ax2.texts] == ["0.71", "0.69", "n/a"]
    assert ax1.get_ylabel() == "RMS point error (px)"
    colours = [b.get_facecolor() for b in ax1.patches]
    assert colours == [b.get_facecolor() for b in ax2.patches] and len(set(colours)) == 3


def test_metrics_bars_method_column_and_errors(capture):
    t = pd.DataFrame({"method": ["a", "b"], "score": [1.0, -0.5]})
    plot_metrics_bars(t, "u.png", metrics=["score"])
    assert [x.get_text() for x in capture[0].axes[0].get_xticklabels()] == ["a", "b"]
    with pytest.raises(InvalidSignalError, match=r"no column\(s\) \['rmse_px'\].*available"):
        plot_metrics_bars(t, "u.png", metrics=("rmse_px",))
    with pytest.raises(InvalidSignalError, match="metrics is empty"):
        plot_metrics_bars(t, "u.png", metrics=())
    with pytest.raises(InvalidSignalError, match=r"must be a pandas\.DataFrame"):
        plot_metrics_bars({"score": [1]}, "u.png", metrics=("score",))


def test_sweep_heatmap_cells_and_chosen_box(sweep_table, capture):
    plot_sweep_heatmap(sweep_table, "u.png", chosen={2: (3, 0), 4: (2, 1)}, facet="u_dim")
    (fig,) = capture
    panels = [a for a in fig.axes if a.images]
    assert len(panels) == 2
    for ax, u, (cx, cy) in zip(panels, (2, 4), ((3, 0), (2, 1)), strict=True):
        grid = ax.images[0].get_array()
        assert grid.shape == (4, 5)  # (n_stoch values, n_det values), origin lower
        sub = sweep_table[sweep_table.u_dim == u]
        expected = sub.pivot(index="n_stoch", columns="n_det", values="rmse_px").to_numpy()
        np.testing.assert_allclose(grid, expected)
        (box,) = [p for p in ax.patches if isinstance(p, Rectangle)]
        assert box.get_xy() == (cx - 1 - 0.5, cy - 0.5)  # n_det starts at 1, n_stoch at 0
        bold = [t.get_text() for t in ax.texts if t.get_fontweight() == "bold"]
        assert bold == [f"{expected.min():.3g}"]
        assert ax.get_xlabel() == "deterministic order $n_d$"
        assert f"automatic ({cx}, {cy})" in ax.get_title()


def test_sweep_heatmap_missing_cells_and_errors(sweep_table, capture):
    one = sweep_table[sweep_table.u_dim == 2].iloc[:-1]
    plot_sweep_heatmap(one, "u.png")
    grid = capture[0].axes[0].images[0].get_array()
    assert np.ma.is_masked(grid) and grid.mask.sum() == 1 and grid.mask[-1, -1]
    with pytest.raises(InvalidSignalError, match=r"rows sharing a grid cell .* facet"):
        plot_sweep_heatmap(sweep_table, "u.png")
    with pytest.raises(InvalidSignalError, match="not on the grid"):
        plot_sweep_heatmap(one, "u.png", chosen=(9, 9))
    with pytest.raises(InvalidSignalError, match=r"no column\(s\) \['u'\]"):
        plot_sweep_heatmap(one, "u.png", facet="u")
    bad = one.assign(n_det=one.n_det.astype(float).where(one.index != one.index[0], np.nan))
    with pytest.raises(InvalidSignalError, match=r"column 'n_det' .* NaN/Inf"):
        plot_sweep_heatmap(bad, "u.png")


def test_atomic_write_leaves_nothing_on_failure(tmp_path, points):
    truth, synth = points
    with pytest.raises(InvalidSignalError):
        plot_error_field(np.zeros((5, 5, 3), np.uint8), truth, synth[:3], tmp_path / "f.png", 0)
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------
# scores of sampled motion
# --------------------------------------------------------------------------------------
def _comparison_table() -> pd.DataFrame:
    rows = []
    for metric, sense in (("energy_score", "lower"), ("aperture_corr", "higher")):
        for method, d in (("gaussian", 0.1), ("deterministic", 0.5), ("full", np.nan)):
            rows.append(
                {
                    "method": method,
                    "metric": metric,
                    "sense": sense,
                    "diff": d,
                    "diff_low": d - 0.2,
                    "diff_high": d + 0.1,
                }
            )
    return pd.DataFrame(rows)


def test_pit_histograms_are_densities(capture):
    plot_pit_histograms({"full": np.full(10, 5), "gaussian": np.arange(10) + 1}, "p.png")
    (fig,) = capture
    ax = fig.axes[0]
    heights = [b.get_height() for b in ax.patches]
    np.testing.assert_allclose(heights, 1.0)  # uniform counts: density 1 in every bin
    assert "TV from uniform 0.000" in ax.get_title()
    assert len(fig.axes) == 2
    with pytest.raises(InvalidSignalError, match="no sampled method"):
        plot_pit_histograms({}, "p.png")
    with pytest.raises(InvalidSignalError, match="non-negative bin counts"):
        plot_pit_histograms({"full": np.zeros(10)}, "p.png")


def test_spectra_draw_truth_first_and_skip_undefined(capture):
    f = np.linspace(0, 12.5, 17)
    psd = {"truth": 1 / (1 + f), "full": 2 / (1 + f), "mean_shape": np.zeros(17)}
    plot_spectra({"aperture": f, "velocity": f}, {"aperture": psd, "velocity": psd}, "s.png")
    (fig,) = capture
    labels = [ln.get_label() for ln in fig.axes[0].lines]
    assert labels == ["truth", "full"]  # the motionless method has no log spectrum
    np.testing.assert_allclose(fig.axes[0].lines[0].get_xdata(), f[1:])


def test_score_differences_show_intervals(capture):
    plot_score_differences(_comparison_table(), "d.png")
    (fig,) = capture
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["gaussian", "deterministic"]
    assert "lower is better" in ax.get_title()
    assert "higher is better" in fig.axes[1].get_title()
    with pytest.raises(InvalidSignalError, match="none of the metrics"):
        plot_score_differences(_comparison_table(), "d.png", metrics=("rmse_px",))


def test_point_error_trace_draws_unmeasured_frames_as_gaps(capture):
    e = np.linspace(1.0, 2.0, 50)
    e[10:20] = np.nan
    plot_point_error_trace(e, 25.0, "u.png", point_index=3)
    (fig,) = capture
    assert "mean 1.5" in fig.axes[0].get_legend().get_texts()[0].get_text()
    with pytest.raises(InvalidSignalError, match="NaN"):
        plot_point_error_trace(np.full(5, np.nan), 25.0, "u.png", 0)
