"""The baselines rule: every baseline of a dataset fitted once on the model's training
sequences, and read back by the evaluation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from facedyn.pipeline._common import PathLike, as_evaluate_params, write_json
from facedyn.pipeline.fit import training_clips


def fit_baselines_dataset(
    model_path: PathLike,
    train_tracks: list[PathLike],
    train_sounds: list[PathLike],
    out: PathLike,
    *,
    split: Mapping[str, Any],
    params: Mapping[str, Any] | None = None,
    summary: PathLike | None = None,
):
    """Fit every baseline once on the model's training sequences; save them (one file).

    ``summary`` (JSON) gets what each baseline chose (window, penalty, orders, SIPPY's order
    and horizon) and the ones skipped, with why.
    """
    from facedyn.evaluate.baselines import baseline_info
    from facedyn.evaluate.protocol import fit_baselines
    from facedyn.io.modelfile import FacedynModel, save_model
    from facedyn.pipeline._inputs import training_set
    from facedyn.synthesis.synthesizer import load_face_model

    model = load_face_model(model_path)
    clips = training_clips(train_tracks, train_sounds, [None] * len(train_tracks), split)
    fitted, skipped = fit_baselines(model, training_set(clips, model), as_evaluate_params(params))
    info = {k: baseline_info(k, b) for k, b in fitted.items()}
    save_model(
        out,
        FacedynModel(
            components=fitted,
            metadata={"kind": "facedyn.Baselines", "skipped": skipped, "info": info},
        ),
    )
    if summary is not None:
        write_json(summary, {"baselines": info, "skipped": skipped})
    return fitted, skipped


def load_baselines(path: PathLike) -> tuple[dict[str, Any], dict[str, str]]:
    """The baselines written by :func:`fit_baselines_dataset`: (fitted, skipped)."""
    import facedyn.evaluate.baselines  # noqa: F401 (registers the classes a file may rebuild)
    from facedyn.errors import CorruptModelError
    from facedyn.io.modelfile import load_model

    m = load_model(path)
    if m.metadata.get("kind") != "facedyn.Baselines":
        raise CorruptModelError(
            f"{path} is a facedyn model file but not fitted baselines; write it with the "
            "workflow's rule baselines (facedyn.pipeline.baselines.fit_baselines_dataset)."
        )
    return dict(m.components), dict(m.metadata.get("skipped", {}))
