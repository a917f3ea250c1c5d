# GRID corpus, speaker s1 (240 sentences, 360x288 at 25 fps, CC BY 4.0), read from data/grid/s1,
# where `make grid SPEAKER=s1` puts them (downloaded from doi 10.5281/zenodo.3625687, or linked
# to ../shared/data/grid/s1 when that copy exists; every file checked against SHA-256 sums).
# Fixed split: the clip table lists the 240 clips sorted by name, every 6th one (rows 6, 12,
# ..., 240) tests, the other 200 train (bbaf3s, the first, is the tracking reference).
#   make grid SPEAKER=s1
#   .venv/bin/snakemake --configfile config/grid.yaml --cores 2
dataset: grid_s1
clips: config/grid_clips.tsv
clips_root: data/grid/s1

tracking:
  # the defaults: every size (window, spacing, thresholds) follows the detected face (~140 px here)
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
  kind: clips

model:
  # the package defaults: look-ahead (audio.lead_ms), horizon (0.2-0.8 s) and n_det chosen
  # together by leave-clips-out cross-validation, each held-out clip simulated as a test clip
  # is (at rest for its first input, a typical clip's level); paper or output-error method by
  # the same cross-validation; n_stoch by the held-out one-step prediction; shape coordinates
  # by the variance rule capped at max_shape_components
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
  bootstrap: 2000
  bootstrap_seed: 0
  filmstrip_frames: 6

sweep:
  # speech features and input dimension at the automatic (cross-validated) orders, chosen on
  # every 5th training clip (40 validation clips), never on the 40 test clips: features, u_dim
  # and n_det on the deterministic mode's RMSE (px, mean over the n_stoch tried), then n_stoch
  # on the full model's energy score among the points of those. results/grid_s1/sweep/
  # chosen.json records both; model.from_sweep (false here) would fit the model with them.
  n_det: [null]
  n_stoch: [null]
  # (two points: each fit runs the look-ahead search, a few minutes on GRID)
  u_dim: [4]
  features: [periodogram, mfcc]
  samples: 5
  criterion_deterministic: deterministic_rmse_px  # features, u_dim, n_det
  criterion_stochastic: full_energy_score         # n_stoch, at the chosen features, u_dim, n_det
  validation_fraction: 0.2
