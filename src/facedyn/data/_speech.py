"""Speech-like audio synthesis for the demo clip (private helper of :mod:`facedyn.data.demo`).

A small source-filter synthesiser in the spirit of Klatt (1980): a jittered glottal pulse
train (Rosenberg pulse, differentiated for lip radiation) is passed through a cascade of four
second-order formant resonators whose centre frequencies glide between vowel targets;
consonant onsets are bursts of band-pass filtered noise; syllables (3-6 per second) are grouped
into phrases separated by pauses. Everything is drawn from one ``numpy.random.Generator`` so
the same seed gives the same samples bit for bit.

References
----------
D. H. Klatt, "Software for a cascade/parallel formant synthesizer", JASA 67(3), 1980.
A. E. Rosenberg, "Effect of glottal pulse shape on the quality of natural vowels",
JASA 49(2B), 1971.
G. E. Peterson, H. L. Barney, "Control methods used in a study of the vowels",
JASA 24(2), 1952 (formant targets).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

__all__ = ["SpeechTrack", "synthesize_speech"]

#: Vowel formant targets (F1..F4, Hz), after Peterson & Barney (1952), adult speakers.
VOWELS: dict[str, tuple[float, float, float, float]] = {
    "a": (730.0, 1090.0, 2440.0, 3400.0),
    "ae": (660.0, 1720.0, 2410.0, 3450.0),
    "e": (530.0, 1840.0, 2480.0, 3500.0),
    "i": (270.0, 2290.0, 3010.0, 3700.0),
    "o": (570.0, 840.0, 2410.0, 3350.0),
    "u": (300.0, 870.0, 2240.0, 3300.0),
    "er": (490.0, 1350.0, 1690.0, 3300.0),
}
#: Formant bandwidths (Hz).
BANDWIDTHS = (80.0, 100.0, 140.0, 200.0)
#: Consonant burst kinds: (low Hz, high Hz, min s, max s, relative gain).
CONSONANTS: dict[str, tuple[float, float, float, float, float]] = {
    "t": (2500.0, 6000.0, 0.012, 0.025, 0.9),
    "k": (1500.0, 3500.0, 0.015, 0.030, 0.8),
    "p": (600.0, 2000.0, 0.010, 0.020, 0.7),
    "s": (4000.0, 9000.0, 0.060, 0.120, 0.45),
    "sh": (2000.0, 5000.0, 0.060, 0.110, 0.45),
    "f": (1200.0, 8000.0, 0.050, 0.090, 0.25),
}
BLOCK = 128  # samples per block of constant formant coefficients (2.9 ms at 44.1 kHz)


@dataclass(frozen=True)
class SpeechTrack:
    """Synthetic speech and its score.

    Attributes
    ----------
    samples : ndarray of shape (n_samples,), float32 in [-1, 1]
    rate : int
        Sample rate in Hz.
    syllable_onsets : ndarray of shape (n_syllables,)
        Onset time of each syllable's vowel in seconds.
    f0 : ndarray of shape (n_samples,)
        Fundamental frequency contour in Hz (0 where unvoiced).
    """

    samples: np.ndarray
    rate: int
    syllable_onsets: np.ndarray
    f0: np.ndarray


def _rosenberg(phase: np.ndarray, open_q: float = 0.4, close_q: float = 0.16) -> np.ndarray:
    """Rosenberg glottal flow for ``phase`` in [0, 1) of each period."""
    g = np.zeros_like(phase)
    rising = phase < open_q
    g[rising] = 0.5 * (1.0 - np.cos(np.pi * phase[rising] / open_q))
    falling = (phase >= open_q) & (phase < open_q + close_q)
    g[falling] = np.cos(0.5 * np.pi * (phase[falling] - open_q) / close_q)
    return g


def _resonator_coeffs(freq: float, bw: float, rate: int) -> tuple[np.ndarray, np.ndarray]:
    """Unity-DC-gain two-pole resonator (Klatt 1980, eq. 2)."""
    r = np.exp(-np.pi * bw / rate)
    c = 2.0 * r * np.cos(2.0 * np.pi * freq / rate)
    a = np.array([1.0, -c, r * r])
    return np.array([a.sum()]), a


def _formant_filter(source: np.ndarray, formants: np.ndarray, rate: int) -> np.ndarray:
    """Cascade of time-varying resonators, coefficients constant over blocks of BLOCK samples.

    ``formants`` has shape (n_samples, 4); the filter state is carried across blocks.
    """
    out = source.astype(np.float64).copy()
    n = out.size
    for k in range(formants.shape[1]):
        zi = np.zeros(2)
        res = np.empty_like(out)
        for start in range(0, n, BLOCK):
            stop = min(start + BLOCK, n)
            f = float(formants[(start + stop) // 2, k])
            b, a = _resonator_coeffs(f, BANDWIDTHS[k], rate)
            res[start:stop], zi = signal.lfilter(b, a, out[start:stop], zi=zi)
        out = res
    return out


def _plan(seconds: float, rng: np.random.Generator, lead_in: float):
    """Draw the score: a list of (start s, consonant or None, vowel, vowel dur s, peak)."""
    names = list(VOWELS)
    cons = [*CONSONANTS, None, None]
    t = lead_in
    plan = []
    while t < seconds - 0.3:
        n_syl = int(rng.integers(4, 10))
        for _ in range(n_syl):
            c = cons[int(rng.integers(len(cons)))]
            c_dur = 0.0 if c is None else float(rng.uniform(*CONSONANTS[c][2:4]))
            v_dur = float(rng.uniform(0.11, 0.20))
            gap = float(rng.uniform(0.02, 0.05))
            if t + c_dur + v_dur > seconds - 0.05:
                break
            plan.append(
                (
                    t,
                    c,
                    c_dur,
                    names[int(rng.integers(len(names)))],
                    v_dur,
                    float(rng.uniform(0.55, 1.0)),
                )
            )
            t += c_dur + v_dur + gap
        t += float(rng.uniform(0.15, 0.35))  # pause between phrases
    return plan


def synthesize_speech(
    seconds: float,
    rate: int = 44100,
    rng: np.random.Generator | None = None,
    lead_in: float = 0.25,
) -> SpeechTrack:
    """Synthesise ``seconds`` of speech-like audio.

    Parameters
    ----------
    seconds : float
        Duration in seconds.
    rate : int
        Sample rate in Hz.
    rng : numpy.random.Generator
        Source of every random choice (syllables, f0 jitter, noise).
    lead_in : float
        Seconds of (near) silence before the first syllable.

    Returns
    -------
    SpeechTrack
        ``samples`` float32 mono in [-1, 1], peak 0.9.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    n = round(seconds * rate)
    t = np.arange(n) / rate
    plan = _plan(seconds, rng, lead_in)

    # --- f0: declining phrase contour + slow wander + per-period jitter (~1 %) ----------
    base = float(rng.uniform(105.0, 125.0))
    knots = np.arange(0.0, seconds + 0.5, 0.25)
    wander = np.interp(t, knots, rng.normal(0.0, 6.0, knots.size))
    f0 = base + 12.0 * np.cos(2 * np.pi * t / 2.3) * 0.5 + wander
    f0 = np.clip(f0, 98.0, 142.0)
    jitter = 1.0 + 0.01 * np.repeat(rng.standard_normal(n // 300 + 1), 300)[:n]
    f0 = f0 * jitter
    phase = np.cumsum(f0) / rate
    flow = _rosenberg(np.mod(phase, 1.0))
    source = np.diff(flow, prepend=0.0)  # lip radiation ~ derivative
    source += 0.02 * rng.standard_normal(n) * flow  # aspiration noise, pitch-synchronous

    # --- voicing envelope and formant tracks ---------------------------------------------
    env = np.zeros(n)
    formants = np.empty((n, 4))
    onsets = []
    targets = [np.array(VOWELS[p[3]]) for p in plan] or [np.array(VOWELS["er"])]
    seg_t = [p[0] + p[2] for p in plan] or [0.0]
    noise = np.zeros(n)
    for i, (t0, c, c_dur, _v, v_dur, peak) in enumerate(plan):
        v0 = t0 + c_dur
        onsets.append(v0)
        a, b = round(v0 * rate), min(n, round((v0 + v_dur) * rate))
        x = np.linspace(0.0, 1.0, b - a)
        attack = np.clip(x / 0.25, 0, 1)
        decay = np.clip((1 - x) / 0.35, 0, 1)
        env[a:b] = np.maximum(env[a:b], peak * np.sin(0.5 * np.pi * attack * decay) ** 2)
        if c is not None:
            lo, hi, _, _, gain = CONSONANTS[c]
            ca, cb = round(t0 * rate), round(v0 * rate)
            burst = rng.standard_normal(cb - ca)
            sos = signal.butter(4, [lo, min(hi, 0.45 * rate)], "bandpass", fs=rate, output="sos")
            burst = signal.sosfilt(sos, burst)
            burst /= np.max(np.abs(burst)) + 1e-12
            xc = np.linspace(0.0, 1.0, cb - ca)
            shape = np.exp(-4.0 * xc) if c in "tkp" else np.sin(np.pi * xc) ** 0.7
            noise[ca:cb] += 0.35 * gain * peak * burst * shape
        _ = i
    # formants glide: piecewise-linear between the vowel targets of successive syllables
    seg_t = np.array(seg_t)
    tgt = np.array(targets)
    for k in range(4):
        formants[:, k] = np.interp(t, seg_t + 0.06, tgt[:, k])
    voiced = _formant_filter(source * env, formants, rate)
    voiced /= np.max(np.abs(voiced)) + 1e-12
    y = voiced + noise
    y += 3e-4 * rng.standard_normal(n)  # recording noise floor (~ -70 dB)
    y *= 0.9 / np.max(np.abs(y))
    return SpeechTrack(
        samples=y.astype(np.float32),
        rate=rate,
        syllable_onsets=np.array(onsets),
        f0=np.where(env > 0, f0, 0.0),
    )
