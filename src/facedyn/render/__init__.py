"""Paper section 5: textured faces, the nearest training frame warped piecewise-affinely
(:mod:`facedyn.render.texture.texture`).
"""
