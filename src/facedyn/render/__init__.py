"""Paper section 5: textured faces, the nearest training frame warped piecewise-affinely.

- :mod:`facedyn.render.warp`: the one piecewise-affine map (triangles, their affine maps, the
  map of points, the backward warp of images);
- :mod:`facedyn.render.texture`: the renderer (:class:`~facedyn.render.texture.TextureRenderer`)
  and the rendered video.
"""
