"""Paper section 5: motion for novel speech.

- :mod:`facedyn.synthesis.synthesizer`: the face model (fit, then deterministic response plus
  samples of the innovations);
- :mod:`facedyn.synthesis.observe`: synthesis from an observed start;
- :mod:`facedyn.synthesis.live`: streaming synthesis from a microphone or a file.
"""
