# Real talking-head recordings (../shared/data/talking, one speaker each, 25 fps, compressed,
# with their original sound): the paper's protocol on each video, its first half trains and
# the second half is synthesized from its speech alone and scored. One video per run (the
# workflow holds one dataset per config): this file runs the anchor video; the two others add
# their overlay (dataset, clip table, and for the 8-s clip a smaller shape model):
#   .venv/bin/snakemake --configfile config/talking.yaml --cores 2
#   .venv/bin/snakemake --configfile config/talking.yaml config/talking_kitchen.yaml --cores 2
#   .venv/bin/snakemake --configfile config/talking.yaml config/talking_hdtf.yaml --cores 2
# The videos are read in place, never copied (clips_root). Every setting below is the
# package default or a declared protocol fixed before any test score was seen; none was tuned
# on these videos.
dataset: talking_anchor
clips: config/talking_anchor.tsv
clips_root: ../shared/data/talking

tracking:
  max_points: 200
  stabilize: similarity  # remove head motion (stored; the model describes the face, not the pose)

audio:
  window_ms: 40
  n_coeffs: 256
  log_power: true
  u_dim: 4
  lead_ms: null  # chosen with the horizon and n_det by leave-clips-out CV (0-400 ms)
  features: periodogram

split:
  kind: half
  train_fraction: 0.5

model:
  # the package defaults: orders by leave-out cross-validation, automatic horizon (at most
  # 0.2 s), shape coordinates by the variance rule capped at max_shape_components
  n_det: null
  n_stoch: null
  horizon: null
  seed: 0
  from_sweep: false  # true: fit with the sweep's choice (sweep/chosen.json) instead

synthesis:
  samples: 5
  seed: 0

evaluate:
  sippy: true
  samples: 20
  block_seconds: 1.0   # the bootstrap resamples 1-s blocks of the test half
  bootstrap: 2000
  bootstrap_seed: 0
  filmstrip_frames: 6

sweep:
  # chosen on the last 20 % of the training half (validation), never on the test half:
  # features, u_dim and n_det on the deterministic mode's RMSE (px, mean over the n_stoch
  # tried), then n_stoch on the full model's energy score among the points of those
  # (sweep/chosen.json records both; model.from_sweep, false here, would fit the model with
  # them); null = the automatic (cross-validated) order
  # (two points: each fit runs the look-ahead search)
  n_det: [null]
  n_stoch: [null]
  u_dim: [4]
  features: [periodogram, mfcc]
  samples: 5
  criterion_deterministic: deterministic_rmse_px  # features, u_dim, n_det
  criterion_stochastic: full_energy_score         # n_stoch, at the chosen features, u_dim, n_det
  validation_fraction: 0.2
