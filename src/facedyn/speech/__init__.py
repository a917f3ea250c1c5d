"""Paper section 3.2: the speech input ``u(t)``, 256 periodogram coefficients per video frame
reduced by PCA (:mod:`facedyn.speech.features`).
"""
