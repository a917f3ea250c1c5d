# Overlay of config/talking.yaml for the 8-s HDTF clip. Use it after the base file, never alone:
#   .venv/bin/snakemake --configfile config/talking.yaml config/talking_hdtf.yaml --cores 2
# Its first half is 100 frames: at horizon 5 the decoupled identification needs more windows
# than that for 8 shape coordinates (the windows it needs grow with the outputs), so this clip
# gets 4 (a rule on the training length, declared before any score was seen).
dataset: talking_hdtf
clips: config/talking_hdtf.tsv
model:
  shape_components: 4
