"""Paper sections 3.1 and 5: about 200 registered lower-face points through a video.

- :mod:`facedyn.tracking.params`: the tracker's parameters and its output, :class:`Tracks`;
- :mod:`facedyn.tracking.face`: the face and the lower-face mask;
- :mod:`facedyn.tracking.register`: one point set per speaker, registered into every clip;
- :mod:`facedyn.tracking.tracker`: Shi-Tomasi points and pyramidal Lucas-Kanade on a mesh;
- :mod:`facedyn.tracking.landmarks`: the optional facial-landmark detector.
"""
