"""Reading and writing: video and audio (:mod:`facedyn.io.media`) and the model file
(:mod:`facedyn.io.modelfile`: versioned, no pickle, class paths of older layouts aliased).
"""
