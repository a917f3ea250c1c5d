# Overlay of config/talking.yaml for the 8-s HDTF clip. Use it after the base file, never alone:
#   .venv/bin/snakemake --configfile config/talking.yaml config/talking_hdtf.yaml --cores 2
# Its first half is 100 frames, and the dynamic ICA of the innovations needs 10 samples per
# channel: at most 10 shape coordinates (a rule on the training length, declared before any
# score was seen; the other videos keep the default cap of 20).
dataset: talking_hdtf
clips: config/talking_hdtf.tsv
model:
  max_shape_components: 10
