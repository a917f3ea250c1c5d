"""Figures of the paper (Fig. 1, 3, 4) and quality-control figures, one module per stage.

Every figure is a :class:`matplotlib.figure.Figure` drawn without pyplot and written through
:func:`facedyn.figures._style.save_figure`, so that reruns give identical files.
"""
