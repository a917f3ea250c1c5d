# The README's sweep table ("Speech features and input dimension"): the three speech
# features at u_dim 4 and 16, each at the automatic (cross-validated) orders, chosen as the
# record's own config says (its validation part, never its test clips). Added after a
# record's configs, it changes the sweep only (6 points instead of 2; the model, the
# evaluation and every other output stay as they are, model.from_sweep being false):
#   .venv/bin/snakemake --configfile config/grid.yaml config/sweep_features.yaml --cores 2
#   .venv/bin/python bench/eval_tables.py --dataset grid_s1 --sweep
# It rewrites results/{dataset}/sweep/summary.tsv, chosen.json and heatmap.png.
sweep:
  features: [periodogram, logmel, mfcc]
  u_dim: [4, 16]
