"""One module per rule family: read the inputs, call the science, write the outputs.

The command line (:mod:`facedyn.cli`) and the Snakemake rules (``workflow/scripts``) call these
same functions. Every file is written atomically (see :mod:`facedyn._atomic`).
"""
