# Overlay of config/talking.yaml for the kitchen video (vertical HEVC, two jump cuts: the model
# trains on the tracked segments of the first half, the test half is scored inside its
# segments). Use it after the base file, never alone:
#   .venv/bin/snakemake --configfile config/talking.yaml config/talking_kitchen.yaml --cores 2
dataset: talking_kitchen
clips: config/talking_kitchen.tsv
