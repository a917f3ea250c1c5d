"""Textured rendering of synthesised shapes (paper, section 5).

The paper renders a synthesised shape by warping a texture taken from the training frame whose
shape is closest: the face is covered by a triangle mesh on the tracked points and each triangle
is mapped affinely, ``x -> A(x) x + b(x)`` with ``A, b`` constant on every triangle (the one
piecewise-affine map, :mod:`facedyn.render.warp`).

This module provides

- :class:`TextureRenderer`: a scikit-learn style estimator that stores the training shapes and
  their (JPEG/PNG compressed) frames, and renders new shapes from the nearest training texture;
- :func:`render_video`, :func:`label_frame`, :func:`draw_points`: writing rendered frames;
- :func:`triangulate`, :func:`rasterize_mesh` / :class:`MeshRaster` and
  :func:`warp_piecewise_affine`, from :mod:`facedyn.render.warp`, under their old names here.

Points and images as in :mod:`facedyn.render.warp`; the reference is the paper's section 5
(P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, ECCV 2004).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator, Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from facedyn._estimator import Estimator
from facedyn._progress import Progress
from facedyn._validation import as_array, check_fitted, int_in_range, positive
from facedyn.errors import RenderError
from facedyn.io.modelfile import register_component
from facedyn.render.warp import (
    MeshRaster,
    _as_points,
    _as_triangles,
    rasterize_mesh,
    triangulate,
    warp_piecewise_affine,
)

__all__ = [
    "MeshRaster",
    "TextureRenderer",
    "draw_points",
    "label_frame",
    "rasterize_mesh",
    "render_video",
    "triangulate",
    "warp_piecewise_affine",
]

# --------------------------------------------------------------------------------------
# textured rendering
# --------------------------------------------------------------------------------------
_MAGIC = (b"\xff\xd8\xff", b"\x89PNG\r\n\x1a\n")


def _encode(frame: np.ndarray, jpeg_quality: int | None) -> NDArray[np.uint8]:
    bgr = cv2.cvtColor(frame, cv2.COLOR_RGB2BGR) if frame.ndim == 3 else frame
    if jpeg_quality is None:
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:  # pragma: no cover - OpenCV reports failure only on unsupported input
        raise RenderError(f"cv2.imencode failed on a frame of shape {frame.shape}")
    return buf.reshape(-1)


def _decode(buf: np.ndarray, index: int) -> np.ndarray:
    img = cv2.imdecode(np.asarray(buf, dtype=np.uint8).reshape(-1), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RenderError(
            f"texture {index} is not a decodable JPEG/PNG image; refit the renderer or "
            "check the model file it came from"
        )
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return img


@register_component
class TextureRenderer(Estimator):
    """Render shapes by warping the texture of the nearest training frame (paper, section 5).

    Parameters
    ----------
    triangles : array_like of shape (n_triangles, 3), int, optional
        Mesh triangles; by default :func:`triangulate` of the mean training shape.
    feather_px : float, default 4.0
        Width of the blended seam at the mesh border (see :func:`warp_piecewise_affine`).
    jpeg_quality : int or None, default 90
        Quality (1-100) of the JPEG-compressed textures; ``None`` stores lossless PNG.

    Attributes
    ----------
    triangles_ : ndarray of shape (n_triangles, 3)
        Mesh used for every frame.
    shapes_ : ndarray of shape (n_frames, n_points, 2)
        Training shapes, ``(x, y)`` pixels.
    kdtree_ : scipy.spatial.cKDTree
        Tree over the flattened training shapes, ``(n_frames, 2 n_points)`` (a property
        rebuilt from ``shapes_`` on first use, so a model file need not store it).
    textures_ : list of ndarray of shape (n_bytes,), uint8
        Encoded training frames (``cv2.imencode``; RGB frames are stored as BGR JPEG/PNG).
    frame_shape_ : tuple of int
        Shape of a decoded frame, ``(H, W, 3)`` or ``(H, W)``.

    Notes
    -----
    Section 5: the synthesised shape ``y(t)`` is rendered by choosing the training frame whose
    shape is nearest (L2 over all point coordinates) and warping its texture with the
    piecewise-affine map that takes its shape onto ``y(t)``.

    References
    ----------
    P. Saisan et al., "Modeling and Synthesis of Facial Motion Driven by Speech", ECCV 2004.
    """

    def __init__(
        self,
        triangles: ArrayLike | None = None,
        feather_px: float = 4.0,
        jpeg_quality: int | None = 90,
    ) -> None:
        self.triangles = triangles
        self.feather_px = feather_px
        self.jpeg_quality = jpeg_quality

    # -- fitting -------------------------------------------------------------------------
    def fit(self, shapes: ArrayLike, frames: ArrayLike | Sequence[ArrayLike]) -> TextureRenderer:
        """Store the training shapes and their compressed frames.

        Parameters
        ----------
        shapes : array_like of shape (n_frames, n_points, 2)
            Tracked points of every training frame.
        frames : ndarray of shape (n_frames, H, W, 3) or (n_frames, H, W), uint8, or sequence
            The frames themselves, or a sequence of already encoded JPEG/PNG byte arrays (as in
            ``textures_``, e.g. from a model file).

        Returns
        -------
        self

        Raises
        ------
        RenderError
            Mismatched counts, bad shapes or dtypes, undecodable textures, bad parameters.
        """
        S = as_array(
            shapes,
            "shapes",
            ("n_frames", "n_points", 2),
            error=RenderError,
            at=("frame", "point"),
            nan_fix="fit only on fully tracked frames",
        )
        q = int_in_range(self.jpeg_quality, "jpeg_quality", 1, 100, error=RenderError, none=True)
        positive(self.feather_px, "feather_px", error=RenderError, zero=True)

        n = S.shape[0]
        if isinstance(frames, np.ndarray) and frames.ndim >= 3 and frames.dtype != object:
            items: Sequence = list(frames)
        else:
            items = list(frames)
        if len(items) != n:
            raise RenderError(f"got {n} shapes but {len(items)} frames; give one frame per shape")
        textures: list[NDArray[np.uint8]] = []
        frame_shape: tuple[int, ...] | None = None
        for i, item in enumerate(items):
            if isinstance(item, bytes | bytearray):
                item = np.frombuffer(item, dtype=np.uint8)
            arr = np.asarray(item)
            if arr.ndim == 1:
                if arr.dtype != np.uint8 or not bytes(arr[:8]).startswith(_MAGIC):
                    raise RenderError(
                        f"frame {i} is a 1-D array but not JPEG/PNG bytes; give decoded "
                        "(H, W, 3) uint8 frames or cv2.imencode output"
                    )
                buf = np.ascontiguousarray(arr)
                shape_i = _decode(buf, i).shape if frame_shape is None else frame_shape
            else:
                if arr.dtype != np.uint8 or arr.ndim not in (2, 3):
                    raise RenderError(
                        f"frame {i} must be a uint8 (H, W, 3) RGB or (H, W) grey image, got "
                        f"shape {arr.shape} dtype {arr.dtype}"
                    )
                if arr.ndim == 3 and arr.shape[2] == 1:
                    arr = arr[:, :, 0]
                if arr.ndim == 3 and arr.shape[2] != 3:
                    raise RenderError(f"frame {i} has {arr.shape[2]} channels; expected 3")
                buf = _encode(arr, None if q is None else int(q))
                shape_i = arr.shape
            if frame_shape is None:
                frame_shape = tuple(shape_i)
            elif tuple(shape_i) != frame_shape:
                raise RenderError(
                    f"frame {i} has shape {shape_i} but frame 0 has {frame_shape}; "
                    "all frames must have the same size"
                )
            textures.append(buf)

        if self.triangles is None:
            tri = triangulate(S.mean(axis=0))
        else:
            tri = _as_triangles(self.triangles, S.shape[1])

        self.shapes_ = S
        self.triangles_ = tri
        self.textures_ = textures
        self.frame_shape_ = frame_shape
        self._tree = None
        self._cache = OrderedDict()
        return self

    @property
    def kdtree_(self) -> cKDTree:
        """Tree over the flattened training shapes (built lazily from ``shapes_``)."""
        self._check_fitted()
        tree = getattr(self, "_tree", None)
        if tree is None or tree.n != self.shapes_.shape[0]:
            tree = cKDTree(self.shapes_.reshape(self.shapes_.shape[0], -1))
            self._tree = tree
        return tree

    # -- use -----------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        check_fitted(self, ["shapes_", "textures_", "triangles_"], "fit(shapes, frames)")

    def _shape(self, shape: ArrayLike) -> NDArray[np.float64]:
        return _as_points(shape, "shape", n_points=self.shapes_.shape[1])

    def nearest(self, shape: ArrayLike) -> int:
        """Index of the training shape nearest to ``shape`` (L2 over all coordinates).

        Parameters
        ----------
        shape : array_like of shape (n_points, 2)

        Returns
        -------
        int
        """
        self._check_fitted()
        p = self._shape(shape)
        _, idx = self.kdtree_.query(p.reshape(-1), k=1)
        return int(idx)

    def texture(self, index: int) -> np.ndarray:
        """Decoded training frame ``index`` (``uint8`` RGB, shape ``frame_shape_``)."""
        self._check_fitted()
        index = int(index)
        if not 0 <= index < len(self.textures_):
            raise RenderError(
                f"texture index {index} out of range for {len(self.textures_)} frames"
            )
        cache = getattr(self, "_cache", None)
        if cache is None:  # e.g. a renderer rebuilt from a model file
            cache = self._cache = OrderedDict()
        if index in cache:
            cache.move_to_end(index)
            return cache[index]
        img = _decode(self.textures_[index], index)
        cache[index] = img
        while len(cache) > 8:
            cache.popitem(last=False)
        return img

    def render(self, shape: ArrayLike) -> np.ndarray:
        """Render ``shape`` from the nearest training frame's texture.

        Parameters
        ----------
        shape : array_like of shape (n_points, 2)
            Synthesised points, ``(x, y)`` pixels.

        Returns
        -------
        ndarray of shape ``frame_shape_``, uint8
        """
        self._check_fitted()
        p = self._shape(shape)
        k = self.nearest(p)
        return warp_piecewise_affine(
            self.texture(k),
            self.shapes_[k],
            p,
            self.triangles_,
            outside="source",
            feather_px=float(self.feather_px),
        )

    def render_many(self, shapes: ArrayLike, progress: bool = False) -> Iterator[np.ndarray]:
        """Render a sequence of shapes lazily, one frame at a time.

        Parameters
        ----------
        shapes : array_like of shape (n_frames, n_points, 2)
        progress : bool, default False
            A progress bar over the frames (see :mod:`facedyn._progress`).

        Yields
        ------
        ndarray of shape ``frame_shape_``, uint8
        """
        self._check_fitted()
        S = np.asarray(shapes, dtype=np.float64)
        if S.ndim != 3 or S.shape[1:] != self.shapes_.shape[1:]:
            raise RenderError(
                f"shapes must have shape (n_frames, {self.shapes_.shape[1]}, 2), got {S.shape}"
            )
        with Progress(S.shape[0], "render", unit="frame", enabled=progress) as bar:
            for t in range(S.shape[0]):
                yield self.render(S[t])
                bar.update()


# --------------------------------------------------------------------------------------
# video of a synthesized motion
# --------------------------------------------------------------------------------------
def label_frame(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with ``text`` written in its top-left corner (white on a black outline)."""
    out = np.ascontiguousarray(frame)
    scale = max(0.4, out.shape[0] / 600)
    org = (8, int(22 * scale / 0.7))
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def draw_points(frame: np.ndarray, points: ArrayLike, colour: tuple[int, int, int]) -> np.ndarray:
    """``frame`` with a dot of ``colour`` (RGB) at every ``(x, y)`` of ``points`` (l, 2)."""
    out = np.ascontiguousarray(frame)
    for x, y in np.asarray(points, dtype=np.float64):
        cv2.circle(out, (round(float(x)), round(float(y))), 1, colour, -1, cv2.LINE_AA)
    return out


def render_video(
    model,
    points: ArrayLike,
    audio,
    out,
    *,
    actual_video=None,
    actual_frames: tuple[int, int] | None = None,
    actual_points: ArrayLike | None = None,
    draw: bool = False,
    progress: bool = False,
    preset: str = "veryfast",
) -> None:
    """Write the textured face for ``points`` as H.264 with ``audio`` as its AAC sound track.

    Parameters
    ----------
    model : facedyn.synthesis.synthesizer.FaceModel
        A model fitted with textures (its ``renderer``).
    points : array_like of shape (T, l, 2)
        Synthesized points, one frame per model frame period.
    audio : facedyn.io.media.Audio
        The speech, muxed as the sound track.
    out : path
        Output video (.mp4).
    actual_video, actual_frames : path, (start, stop), optional
        With them the video is side by side: the actual frames | the synthesized ones.
    actual_points : array_like of shape (T, l', 2), optional
        Tracked points drawn (green) on the actual frames when ``draw``.
    draw : bool, default False
        Draw the synthesized (red) and tracked (green) points.
    progress : bool, default False
        A progress bar over the rendered frames.
    preset : str, default "veryfast"
        x264 preset, at :func:`facedyn.io.media.write_video`'s quality (crf 18), as the live
        MP4 (:class:`facedyn.synthesis.live.LiveParams`): a 1280x480 side-by-side video is
        encoded 2.5 times faster than with ``medium``, in a file no larger (bench/render.py).

    Raises
    ------
    RenderError
        The model was fitted without textures.

    Notes
    -----
    Each frame warps the nearest training frame onto the synthesized shape (section 5).
    """
    from facedyn.io.media import iter_frames, write_video

    if model.renderer is None:
        raise RenderError(
            "this model was fitted without textures (FitParams(textures=False)); refit it with "
            "textures to render video."
        )
    pts = np.asarray(points, dtype=np.float64)
    synth = model.renderer.render_many(pts, progress=progress)

    def frames() -> Iterator[np.ndarray]:
        if actual_video is None:
            for t, img in enumerate(synth):
                yield draw_points(img, pts[t], (255, 40, 40)) if draw else img
            return
        a, b = actual_frames or (0, pts.shape[0])
        real = iter_frames(actual_video, start=a, stop=b)
        for t, (img, act) in enumerate(zip(synth, real, strict=False)):
            if draw:
                img = draw_points(img, pts[t], (255, 40, 40))
                if actual_points is not None:
                    act = draw_points(act, np.asarray(actual_points)[t], (40, 220, 40))
            yield np.hstack([label_frame(act, "actual"), label_frame(img, "synthesized")])

    # without x264's AVX-512 code: the same frames give the same bytes (write_video)
    write_video(out, frames(), model.fps, audio=audio, preset=preset, avx512=False)
