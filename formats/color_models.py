"""Reversible colour models (range reduction) as small coders with a JSON configuration.

A colour model maps linear RGB (or any channel set, for the per-channel models)
to the channels that are stored or factorised, and back. The configuration
(``model.config()``, JSON-able, with a ``"name"``) is stored beside the data
(attribute ``color_model``) so that decoding is exact; the ``color_space``
attribute of the btf schemas names the family of the coded channels.

Models (``name``: Bonn colour-model id, what is stored):

- ``"rgb"`` (0): identity; any number of channels.
- ``"yuv"`` (1): ``YUV = M^-1 RGB`` with Bonn's YUV -> RGB matrix
  ``M = [[1, 0, 1.13983], [1, -0.39465, -0.5806], [1, 2.03211, 0]]``; the
  forward matrix is the exact (float64) inverse of ``M``, so decoding Bonn
  data is bit-for-bit Bonn's formula.
- ``"pca"`` (3): ``RGB = C @ matrix + mean`` for a row vector of coded values
  ``C`` (Bonn's convention), encoded by solving that system (no explicit
  inverse); ``mean`` (3,) and ``matrix`` (3, 3) are parameters.
- ``"ycocg"`` (4): ``RGB = [[1, 1, -1], [1, 0, 1], [1, -1, -1]] @ (Y, Co, Cg)``,
  forward ``Y = R/4 + G/2 + B/4``, ``Co = (R - B)/2``, ``Cg = -R/4 + G/2 - B/4``.
- ``"ylog_uv"`` (9): YUV with ``Y -> log(Y + eps)``.
- ``"ylog_ulog_vlog"`` (10): additionally ``U -> sign(U) log(|U| / eps)``
  (Bonn decodes ``sign(U') eps exp(|U'|)``); chroma with ``|U| < eps`` is
  stored as ``sign(U) * 0`` and decodes to ``±eps`` (absolute error < eps).
- ``"yuv_log"`` (11): the paper's transform (Den Brok et al., sec. 4.1):
  ``log(Y + eps), U / (Y + eps), V / (Y + eps)``.
- ``"rgb_log"`` (12): ``log(c + eps)`` per channel; any number of channels.

Safety at ``Y <= 0`` (and ``c <= 0`` for ``rgb_log``): the log models store
``log(max(Y, 0) + eps)``, with the default ``eps = 1e-5`` (Bonn's value,
hard-coded in the Bonn software, not stored in its files). So no log of a
non-positive number is ever taken and every division is by at least ``eps``.
Negative luminance (sensor noise) decodes as ``Y = 0``: the round trip is
exact (to floating point) for ``Y >= 0`` and loses only the negative part of
``Y`` otherwise; U and V (and ``U/(Y+eps)``) are kept exactly. NaN propagates
unchanged (callers check finiteness where they need it).

Accuracy: computations run in float64 and the result is cast back to the
input's floating dtype (integers become float64). In float64 the round trip
holds to ``1e-12 * max|x|`` per pixel over 8 decades of luminance
(``1e-4 .. 1e4``); in float32 to ``2e-6 * max|x|`` (see the property tests).

Examples
--------
>>> import numpy as np
>>> model = get_color_model("yuv_log")
>>> rgb = np.array([[0.5, 1.0, 2.0], [1e-3, 2e-3, 5e-4]])
>>> coded = model.encode(rgb)
>>> bool(np.allclose(model.decode(coded), rgb, rtol=1e-12, atol=0))
True
>>> color_model_from_config(model.config()) == model
True
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .errors import FormatError, SchemaError

if TYPE_CHECKING:
    import dask.array as da

#: Channel names of linear RGB data (what every 3-channel model decodes to).
LINEAR_RGB_NAMES = ("R", "G", "B")

#: Bonn's dynamic-range epsilon (btflib ``drr_eps``; not stored in the files).
BONN_EPS = 1e-5

#: Bonn's YUV -> RGB matrix (btflib ``undecorrelate``), applied to column vectors.
YUV_TO_RGB = np.array(
    [[1.0, 0.0, 1.13983], [1.0, -0.39465, -0.5806], [1.0, 2.03211, 0.0]], dtype=np.float64
)
#: Its exact inverse (float64), RGB -> YUV.
RGB_TO_YUV = np.linalg.solve(YUV_TO_RGB, np.eye(3))
#: Bonn's YCoCg -> RGB matrix, applied to column vectors.
YCOCG_TO_RGB = np.array([[1.0, 1.0, -1.0], [1.0, 0.0, 1.0], [1.0, -1.0, -1.0]], dtype=np.float64)
#: Its exact inverse (the entries are dyadic fractions).
RGB_TO_YCOCG = np.array(
    [[0.25, 0.5, 0.25], [0.5, 0.0, -0.5], [-0.25, 0.5, -0.25]], dtype=np.float64
)


def _is_dask(array: Any) -> bool:
    return type(array).__module__.startswith("dask.") and hasattr(array, "map_blocks")


def _result_dtype(dtype: np.dtype) -> np.dtype:
    return dtype if np.issubdtype(dtype, np.floating) else np.dtype(np.float64)


class ColorModel:
    """Base class: a reversible map between RGB (or channels) and coded channels.

    Subclasses implement ``_encode``/``_decode`` on float64 arrays of shape
    (..., channels) and are frozen dataclasses whose fields are the
    parameters (so equality and hashing compare configurations).
    """

    name: ClassVar[str]
    #: The btf schema ``color_space`` value naming the family of the coded channels.
    color_space: ClassVar[str]
    #: Id of the model in the Bonn BTF formats.
    bonn_code: ClassVar[int]
    #: Required channel count (``None``: any).
    channels: ClassVar[int | None] = 3
    #: Names of the coded channels (3-channel models; per-channel models derive them).
    coded_channels: ClassVar[tuple[str, ...]] = ()
    #: Prefix of a per-channel model's coded names (``"log"``: ``R`` -> ``logR``).
    coded_prefix: ClassVar[str] = ""

    # -- channel names (the one place they are defined) ---------------------
    def coded_names(self, linear: Sequence[str]) -> list[str]:
        """Names of the coded channels for data whose linear channels are ``linear``.

        Examples
        --------
        >>> get_color_model("yuv_log").coded_names(["R", "G", "B"])
        ['logY', 'U/Y', 'V/Y']
        >>> get_color_model("rgb").coded_names(["R", "G", "B"])
        ['R', 'G', 'B']
        """
        self._check_channels(len(linear))
        if self.channels:
            return list(self.coded_channels)
        return [self.coded_prefix + str(c) for c in linear]

    def decoded_names(self, coded: Sequence[str]) -> list[str]:
        """Names of the linear channels that decoding channels named ``coded`` gives.

        A 3-channel model decodes to linear RGB (``R, G, B``); a per-channel model
        keeps the stored names (e.g. spectral bands).

        Examples
        --------
        >>> get_color_model("yuv_log").decoded_names(["logY", "U/Y", "V/Y"])
        ['R', 'G', 'B']
        """
        self._check_channels(len(coded))
        if self.channels:
            return list(LINEAR_RGB_NAMES)
        n = len(self.coded_prefix)
        return [str(c)[n:] if n and str(c).startswith(self.coded_prefix) else str(c) for c in coded]

    # -- public API ---------------------------------------------------------
    def encode(self, rgb: Any, axis: int = -1) -> np.ndarray | da.Array:
        """Map linear values to coded channels.

        Parameters
        ----------
        rgb
            Array (numpy or dask) with the channels along ``axis`` (size 3
            for the RGB models, any size for ``rgb``/``rgb_log``); linear,
            HDR (not clamped), unit 1.
        axis
            The channel axis.

        Returns
        -------
        numpy.ndarray or dask.array.Array
            Coded channels, same shape; float dtype of the input.
        """
        return self._apply(rgb, axis, self._encode)

    def negative_inputs(self, values: np.ndarray) -> int:
        """How many of ``values`` (linear, before :meth:`encode`) this model cannot keep.

        Zero for the linear models; the log models store ``log(max(v, 0) + eps)``,
        so every negative value loses its sign and size: they are counted.
        """
        return 0

    def decode(self, coded: Any, axis: int = -1) -> np.ndarray | da.Array:
        """Exact inverse of :meth:`encode` (see the module notes on ``Y <= 0``).

        Parameters
        ----------
        coded
            Array (numpy or dask) with coded channels along ``axis``.
        axis
            The channel axis.

        Returns
        -------
        numpy.ndarray or dask.array.Array
            Linear values, same shape; float dtype of the input.
        """
        return self._apply(coded, axis, self._decode)

    def config(self) -> dict[str, Any]:
        """JSON-able configuration; ``color_model_from_config(m.config()) == m``."""
        return {"name": self.name, **self._params()}

    def to_json(self) -> str:
        """The configuration as a JSON string (for an HDF5 attribute)."""
        return json.dumps(self.config())

    # -- implementation -----------------------------------------------------
    def _params(self) -> dict[str, Any]:
        return {}

    def _encode(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _decode(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _kernel(self, func: Any) -> tuple[Any, np.ndarray] | None:
        """A compiled ``(kernel, matrix)`` for ``func`` (the numpy path when ``None``)."""
        return None

    def _check_channels(self, n: int) -> None:
        if self.channels is not None and n != self.channels:
            raise SchemaError(
                f"colour model {self.name!r}: expected {self.channels} channels along the "
                f"channel axis, found {n}"
            )

    def _apply(self, array: Any, axis: int, func: Any) -> np.ndarray | da.Array:
        ndim = np.ndim(array)
        if ndim == 0:
            raise SchemaError(f"colour model {self.name!r}: expected an array with a channel axis")
        if not -ndim <= axis < ndim:
            raise SchemaError(
                f"colour model {self.name!r}: channel axis {axis} out of range for {ndim} dims"
            )
        self._check_channels(np.shape(array)[axis])
        if _is_dask(array):
            axis %= ndim
            whole = array.rechunk({axis: -1})
            dtype = _result_dtype(array.dtype)
            return whole.map_blocks(self._apply, axis, func, dtype=dtype)
        x = np.asarray(array)
        out_dtype = _result_dtype(x.dtype)
        kernel = self._kernel(func)
        if kernel is not None and x.size and x.dtype in (np.float32, np.float64):
            kernel_fn, matrix = kernel
            axis %= ndim
            from .color_kernels import as_outer_channel_inner  # numba: loaded on first use

            view = as_outer_channel_inner(x, axis)
            out = np.empty(view.shape, dtype=out_dtype)
            kernel_fn(view, matrix, float(self.eps), out)
            return out.reshape(x.shape)
        work = np.moveaxis(x.astype(np.float64, copy=False), axis, -1)
        out = func(work)
        return np.moveaxis(out, -1, axis).astype(out_dtype, copy=False)


def _linear(x: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Apply ``matrix`` to column vectors stored along the last axis."""
    return x @ matrix.T


def _log_offset(y: np.ndarray, eps: float) -> np.ndarray:
    """``log(max(y, 0) + eps)``: never a log of a non-positive number."""
    return np.log(np.maximum(y, 0.0) + eps)


def _check_eps(eps: float, name: str) -> float:
    eps = float(eps)
    if not (math.isfinite(eps) and eps > 0):
        raise FormatError(f"colour model {name!r}: eps must be a positive finite number, got {eps}")
    return eps


@dataclass(frozen=True)
class RGB(ColorModel):
    """Identity (Bonn 0): the stored values are linear RGB (or any channels)."""

    name: ClassVar[str] = "rgb"
    color_space: ClassVar[str] = "linear_rgb"
    bonn_code: ClassVar[int] = 0
    channels: ClassVar[int | None] = None

    def _encode(self, x: np.ndarray) -> np.ndarray:
        return x.copy()

    def _decode(self, x: np.ndarray) -> np.ndarray:
        return x.copy()


@dataclass(frozen=True)
class YUV(ColorModel):
    """Bonn YUV (Bonn 1), linear."""

    name: ClassVar[str] = "yuv"
    coded_channels: ClassVar[tuple[str, ...]] = ("Y", "U", "V")
    color_space: ClassVar[str] = "yuv"
    bonn_code: ClassVar[int] = 1

    def _encode(self, x: np.ndarray) -> np.ndarray:
        return _linear(x, RGB_TO_YUV)

    def _decode(self, x: np.ndarray) -> np.ndarray:
        return _linear(x, YUV_TO_RGB)


@dataclass(frozen=True)
class YCoCg(ColorModel):
    """YCoCg (Bonn 4), linear."""

    name: ClassVar[str] = "ycocg"
    coded_channels: ClassVar[tuple[str, ...]] = ("Y", "Co", "Cg")
    color_space: ClassVar[str] = "ycocg"
    bonn_code: ClassVar[int] = 4

    def _encode(self, x: np.ndarray) -> np.ndarray:
        return _linear(x, RGB_TO_YCOCG)

    def _decode(self, x: np.ndarray) -> np.ndarray:
        return _linear(x, YCOCG_TO_RGB)


@dataclass(frozen=True)
class PCA(ColorModel):
    """A per-material colour PCA (Bonn 3): ``rgb = coded @ matrix + mean``.

    Parameters
    ----------
    mean
        (3,) mean colour.
    matrix
        (3, 3) transformation (rows: principal colour directions); must be
        invertible.
    """

    name: ClassVar[str] = "pca"
    coded_channels: ClassVar[tuple[str, ...]] = ("pca0", "pca1", "pca2")
    # No PCA value exists in the schema's COLOR_SPACES: a linear luma/chroma-like
    # decorrelation, like YUV; ``color_model`` holds the exact parameters.
    color_space: ClassVar[str] = "yuv"
    bonn_code: ClassVar[int] = 3

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    matrix: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    _m: np.ndarray = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=np.float64)
        matrix = np.asarray(self.matrix, dtype=np.float64)
        if mean.shape != (3,) or matrix.shape != (3, 3):
            raise FormatError(
                f"colour model 'pca': expected mean (3,) and matrix (3, 3), found "
                f"{mean.shape} and {matrix.shape}"
            )
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(matrix))):
            raise FormatError("colour model 'pca': mean and matrix must be finite")
        if np.linalg.cond(matrix) > 1e12:
            raise FormatError(
                f"colour model 'pca': the matrix is singular (condition number "
                f"{np.linalg.cond(matrix):.3g}); it cannot be inverted to encode"
            )
        object.__setattr__(self, "mean", tuple(float(v) for v in mean))
        object.__setattr__(self, "matrix", tuple(tuple(float(v) for v in r) for r in matrix))
        object.__setattr__(self, "_m", matrix)

    def _params(self) -> dict[str, Any]:
        return {"mean": list(self.mean), "matrix": [list(r) for r in self.matrix]}

    def _encode(self, x: np.ndarray) -> np.ndarray:
        # coded @ M = x - mean  <=>  M^T coded^T = (x - mean)^T
        centred = (x - np.asarray(self.mean)).reshape(-1, 3)
        coded = np.linalg.solve(self._m.T, centred.T).T
        return coded.reshape(x.shape)

    def _decode(self, x: np.ndarray) -> np.ndarray:
        return x @ self._m + np.asarray(self.mean)


@dataclass(frozen=True)
class _LogModel(ColorModel):
    eps: float = BONN_EPS

    def __post_init__(self) -> None:
        object.__setattr__(self, "eps", _check_eps(self.eps, self.name))

    def _params(self) -> dict[str, Any]:
        return {"eps": self.eps}

    def negative_inputs(self, values: np.ndarray) -> int:  # noqa: D102 (see ColorModel)
        return int(np.count_nonzero(np.asarray(values) < 0))


@dataclass(frozen=True)
class YlogUV(_LogModel):
    """Bonn 9: ``log(Y + eps), U, V``."""

    name: ClassVar[str] = "ylog_uv"
    coded_channels: ClassVar[tuple[str, ...]] = ("logY", "U", "V")
    color_space: ClassVar[str] = "yuv_log"
    bonn_code: ClassVar[int] = 9

    def _encode(self, x: np.ndarray) -> np.ndarray:
        yuv = _linear(x, RGB_TO_YUV)
        yuv[..., 0] = _log_offset(yuv[..., 0], self.eps)
        return yuv

    def _decode(self, x: np.ndarray) -> np.ndarray:
        yuv = x.copy()
        yuv[..., 0] = np.exp(x[..., 0]) - self.eps
        return _linear(yuv, YUV_TO_RGB)


@dataclass(frozen=True)
class YlogUlogVlog(_LogModel):
    """Bonn 10: ``log(Y + eps), sign(U) log(|U|/eps), sign(V) log(|V|/eps)``.

    Chroma below ``eps`` in magnitude is stored as 0 (times its sign) and
    decodes to ``±eps``: absolute error below ``eps``.
    """

    name: ClassVar[str] = "ylog_ulog_vlog"
    coded_channels: ClassVar[tuple[str, ...]] = ("logY", "logU", "logV")
    color_space: ClassVar[str] = "yuv_log"
    bonn_code: ClassVar[int] = 10

    def _encode(self, x: np.ndarray) -> np.ndarray:
        yuv = _linear(x, RGB_TO_YUV)
        yuv[..., 0] = _log_offset(yuv[..., 0], self.eps)
        chroma = yuv[..., 1:]
        magnitude = np.log(np.maximum(np.abs(chroma), self.eps) / self.eps)
        yuv[..., 1:] = np.sign(chroma) * magnitude
        return yuv

    def _decode(self, x: np.ndarray) -> np.ndarray:
        yuv = np.empty_like(x)
        yuv[..., 0] = np.exp(x[..., 0]) - self.eps
        chroma = x[..., 1:]
        yuv[..., 1:] = np.sign(chroma) * np.exp(np.abs(chroma) + math.log(self.eps))
        return _linear(yuv, YUV_TO_RGB)


@dataclass(frozen=True)
class YUVLog(_LogModel):
    """The paper's range reduction (Bonn 11): ``log(Y + eps), U/(Y + eps), V/(Y + eps)``."""

    name: ClassVar[str] = "yuv_log"
    coded_channels: ClassVar[tuple[str, ...]] = ("logY", "U/Y", "V/Y")
    color_space: ClassVar[str] = "yuv_log"
    bonn_code: ClassVar[int] = 11

    def _encode(self, x: np.ndarray) -> np.ndarray:
        yuv = _linear(x, RGB_TO_YUV)
        scale = np.maximum(yuv[..., 0], 0.0) + self.eps  # >= eps: a safe divisor
        yuv[..., 0] = np.log(scale)
        yuv[..., 1:] /= scale[..., None]
        return yuv

    def _kernel(self, func: Any) -> tuple[Any, np.ndarray] | None:
        from . import color_kernels

        if func == self._encode:
            return color_kernels.yuv_log_encode, RGB_TO_YUV
        if func == self._decode:
            return color_kernels.yuv_log_decode, YUV_TO_RGB
        return None

    def _decode(self, x: np.ndarray) -> np.ndarray:
        scale = np.exp(x[..., 0])  # = Y + eps
        yuv = np.empty_like(x)
        yuv[..., 0] = scale - self.eps
        yuv[..., 1:] = x[..., 1:] * scale[..., None]
        return _linear(yuv, YUV_TO_RGB)


@dataclass(frozen=True)
class RGBLog(_LogModel):
    """Bonn 12: ``log(c + eps)`` per channel (any number of channels)."""

    name: ClassVar[str] = "rgb_log"
    coded_prefix: ClassVar[str] = "log"
    # No log-RGB value exists in the schema's COLOR_SPACES; ``color_model`` is exact.
    color_space: ClassVar[str] = "linear_rgb"
    bonn_code: ClassVar[int] = 12
    channels: ClassVar[int | None] = None

    def _encode(self, x: np.ndarray) -> np.ndarray:
        return _log_offset(x, self.eps)

    def _decode(self, x: np.ndarray) -> np.ndarray:
        return np.exp(x) - self.eps


#: Every model by name.
COLOR_MODELS: dict[str, type[ColorModel]] = {
    cls.name: cls for cls in (RGB, YUV, PCA, YCoCg, YlogUV, YlogUlogVlog, YUVLog, RGBLog)
}
#: Bonn colour-model id -> model class (2 = Lab, 5/6 = spectral are not supported).
BONN_CODES: dict[int, type[ColorModel]] = {cls.bonn_code: cls for cls in COLOR_MODELS.values()}


def get_color_model(name: str, **params: Any) -> ColorModel:
    """The colour model called ``name`` with its parameters.

    Parameters
    ----------
    name
        One of :data:`COLOR_MODELS` (``rgb``, ``yuv``, ``pca``, ``ycocg``,
        ``ylog_uv``, ``ylog_ulog_vlog``, ``yuv_log``, ``rgb_log``).
    **params
        ``eps`` for the log models; ``mean`` and ``matrix`` for ``pca``.

    Examples
    --------
    >>> get_color_model("yuv_log", eps=1e-4).config()
    {'name': 'yuv_log', 'eps': 0.0001}
    """
    cls = COLOR_MODELS.get(name)
    if cls is None:
        raise FormatError(f"unknown colour model {name!r}; known models: {', '.join(COLOR_MODELS)}")
    try:
        return cls(**params)
    except TypeError as exc:
        raise FormatError(
            f"colour model {name!r}: bad parameters {sorted(params)} ({exc})"
        ) from None


def color_model_from_config(config: Mapping[str, Any] | str) -> ColorModel:
    """Rebuild a model from :meth:`ColorModel.config` (a dict or its JSON string).

    Examples
    --------
    >>> color_model_from_config({"name": "ycocg"}).name
    'ycocg'
    """
    if isinstance(config, str | bytes):
        try:
            config = json.loads(config)
        except ValueError as exc:
            raise FormatError(f"colour model configuration is not JSON: {exc}") from None
    if not isinstance(config, Mapping) or "name" not in config:
        raise FormatError(f"colour model configuration needs a 'name', got {config!r}")
    params = {k: v for k, v in config.items() if k != "name"}
    return get_color_model(str(config["name"]), **params)


def bonn_color_model(code: int, params: Mapping[str, Any] | None = None) -> ColorModel:
    """The model of a Bonn BTF file's colour-model id.

    Parameters
    ----------
    code
        0 (RGB), 1 (YUV), 3 (PCA), 4 (YCoCg), 9 (log Y, U, V),
        10 (log Y, log U, log V), 11 (log Y, U/Y, V/Y), 12 (log RGB).
    params
        ``mean`` (3,) and ``matrix`` (3, 3) (the file's colour mean and
        transformation matrix, used by PCA only), and ``eps`` (default
        :data:`BONN_EPS`, used by the log models only). Keys a model does not
        use are ignored, so a reader may pass everything the file holds.

    Examples
    --------
    >>> bonn_color_model(11).name
    'yuv_log'
    """
    cls = BONN_CODES.get(int(code))
    if cls is None:
        known = ", ".join(f"{c} ({m.name})" for c, m in sorted(BONN_CODES.items()))
        raise FormatError(f"unsupported Bonn colour model {code}; supported: {known}")
    params = dict(params or {})
    if cls is PCA:
        kwargs = {k: np.asarray(params[k]).tolist() for k in ("mean", "matrix") if k in params}
        return cls(**kwargs)
    if issubclass(cls, _LogModel):
        return cls(eps=float(params.get("eps", BONN_EPS)))
    return cls()
