"""Paper section 4: the model of eq. (3) identified from data.

- :mod:`facedyn.identify.shape`: the shape PCA of eq. (2);
- :mod:`facedyn.identify.sysid`: subspace identification of the decoupled model, eq. (3)
  (section 4.1, with :mod:`facedyn.identify._subspace` and :mod:`facedyn.identify._oe`);
- :mod:`facedyn.identify.ica`: dynamic ICA of the innovations, eq. (9)-(10) (section 4.2);
- :mod:`facedyn.identify.orders`: the order sweep's settings and choice;
- :mod:`facedyn.identify.lookahead`: how far ahead the speech drives the face.
"""
