"""Inputs facedyn makes or fetches: the synthetic demo clip with its ground truth
(:mod:`facedyn.data.demo`) and one speaker of the GRID corpus (:mod:`facedyn.data.grid`).
"""
