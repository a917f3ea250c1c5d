# GRID corpus, all 34 speakers in one run: one dataset per speaker (its own tracking reference,
# model, tests and sweep under results/grid_sN/) and results/summary/ comparing the methods
# across speakers. Every setting is config/grid.yaml's (the same declared protocol, nothing
# tuned per speaker); only the clip tables and folders differ. Not run by the tests.
#   1. data: make grid SPEAKER=sN for each speaker (data/grid/sN/; see
#      bench/results/README_multi_section.md for speakers without kept SHA-256 sums)
#   2. clip tables config/grid_all/sN.tsv for s2..s34 (s1 uses config/grid_clips.tsv): 240
#      sentences per speaker spread over the sorted names, every 6th row tests (the rule that
#      made s1's table); the loop is in bench/results/README_multi_section.md
#   3. .venv/bin/snakemake --profile profiles/slurm --configfile config/grid_all.yaml
split:
  kind: clips

tracking:
  max_points: 200
  stabilize: similarity

audio:
  window_ms: 40
  n_coeffs: 256
  log_power: true
  u_dim: 4
  lead_ms: null  # chosen with the horizon and n_det by leave-clips-out CV (0-400 ms)
  features: periodogram

model:
  n_det: null
  n_stoch: null
  horizon: null
  seed: 0
  from_sweep: false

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
  n_det: [null]
  n_stoch: [null]
  u_dim: [4]
  features: [periodogram, mfcc]
  samples: 5
  criterion_deterministic: deterministic_rmse_px  # features, u_dim, n_det
  criterion_stochastic: full_energy_score         # n_stoch, at the chosen features, u_dim, n_det
  validation_fraction: 0.2

datasets:
  - {name: grid_s1, clips: config/grid_clips.tsv, clips_root: data/grid/s1}
  - {name: grid_s2, clips: config/grid_all/s2.tsv, clips_root: data/grid/s2}
  - {name: grid_s3, clips: config/grid_all/s3.tsv, clips_root: data/grid/s3}
  - {name: grid_s4, clips: config/grid_all/s4.tsv, clips_root: data/grid/s4}
  - {name: grid_s5, clips: config/grid_all/s5.tsv, clips_root: data/grid/s5}
  - {name: grid_s6, clips: config/grid_all/s6.tsv, clips_root: data/grid/s6}
  - {name: grid_s7, clips: config/grid_all/s7.tsv, clips_root: data/grid/s7}
  - {name: grid_s8, clips: config/grid_all/s8.tsv, clips_root: data/grid/s8}
  - {name: grid_s9, clips: config/grid_all/s9.tsv, clips_root: data/grid/s9}
  - {name: grid_s10, clips: config/grid_all/s10.tsv, clips_root: data/grid/s10}
  - {name: grid_s11, clips: config/grid_all/s11.tsv, clips_root: data/grid/s11}
  - {name: grid_s12, clips: config/grid_all/s12.tsv, clips_root: data/grid/s12}
  - {name: grid_s13, clips: config/grid_all/s13.tsv, clips_root: data/grid/s13}
  - {name: grid_s14, clips: config/grid_all/s14.tsv, clips_root: data/grid/s14}
  - {name: grid_s15, clips: config/grid_all/s15.tsv, clips_root: data/grid/s15}
  - {name: grid_s16, clips: config/grid_all/s16.tsv, clips_root: data/grid/s16}
  - {name: grid_s17, clips: config/grid_all/s17.tsv, clips_root: data/grid/s17}
  - {name: grid_s18, clips: config/grid_all/s18.tsv, clips_root: data/grid/s18}
  - {name: grid_s19, clips: config/grid_all/s19.tsv, clips_root: data/grid/s19}
  - {name: grid_s20, clips: config/grid_all/s20.tsv, clips_root: data/grid/s20}
  - {name: grid_s21, clips: config/grid_all/s21.tsv, clips_root: data/grid/s21}
  - {name: grid_s22, clips: config/grid_all/s22.tsv, clips_root: data/grid/s22}
  - {name: grid_s23, clips: config/grid_all/s23.tsv, clips_root: data/grid/s23}
  - {name: grid_s24, clips: config/grid_all/s24.tsv, clips_root: data/grid/s24}
  - {name: grid_s25, clips: config/grid_all/s25.tsv, clips_root: data/grid/s25}
  - {name: grid_s26, clips: config/grid_all/s26.tsv, clips_root: data/grid/s26}
  - {name: grid_s27, clips: config/grid_all/s27.tsv, clips_root: data/grid/s27}
  - {name: grid_s28, clips: config/grid_all/s28.tsv, clips_root: data/grid/s28}
  - {name: grid_s29, clips: config/grid_all/s29.tsv, clips_root: data/grid/s29}
  - {name: grid_s30, clips: config/grid_all/s30.tsv, clips_root: data/grid/s30}
  - {name: grid_s31, clips: config/grid_all/s31.tsv, clips_root: data/grid/s31}
  - {name: grid_s32, clips: config/grid_all/s32.tsv, clips_root: data/grid/s32}
  - {name: grid_s33, clips: config/grid_all/s33.tsv, clips_root: data/grid/s33}
  - {name: grid_s34, clips: config/grid_all/s34.tsv, clips_root: data/grid/s34}
