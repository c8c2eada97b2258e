"""Trajectory codecs: compress a planned state trajectory, decode to a callable.

Every codec encodes ``(times, states)`` with ``states`` of shape (np, n) to a
payload, and decodes a payload to a :class:`Trajectory` that can be evaluated
at ANY times, so a receiver resamples to its own T^j and Np^j [5.21].

Codecs are named by a spec string ``name[:param]`` (``cheb:7``, ``nn:8``)
and travel on the wire as (codec_id, codec_param).
"""

from __future__ import annotations

from bus.codecs.base import Codec, CodecError, Trajectory
from bus.codecs.chebyshev import ChebCodec
from bus.codecs.f16 import F16Codec
from bus.codecs.nn import NNCodec, NNLMCodec
from bus.codecs.raw import Raw32Codec, Raw64Codec

_CODECS: dict[str, type[Codec]] = {
    c.name: c for c in (Raw64Codec, Raw32Codec, F16Codec, ChebCodec, NNCodec, NNLMCodec)
}
_BY_ID: dict[int, type[Codec]] = {c.codec_id: c for c in _CODECS.values()}

__all__ = ["Codec", "CodecError", "Trajectory", "codec_by_id", "codec_from_spec", "codec_names"]


def codec_names() -> list[str]:
    return list(_CODECS)


def codec_from_spec(spec: str) -> Codec:
    """Build a codec from ``name`` or ``name:param``; the error lists what is allowed."""
    name, _, param = spec.partition(":")
    cls = _CODECS.get(name)
    if cls is None:
        raise CodecError(f"codec: unknown {name!r} (allowed: {', '.join(_CODECS)})")
    if not param:
        return cls(cls.default_param)
    try:
        value = int(param)
    except ValueError:
        raise CodecError(f"codec: parameter of {name!r} must be an integer, got {param!r}") from None
    return cls(value)


def codec_by_id(codec_id: int, param: int) -> Codec:
    cls = _BY_ID.get(codec_id)
    if cls is None:
        raise CodecError(f"unknown codec id {codec_id} (known: {sorted(_BY_ID)})")
    return cls(param)
