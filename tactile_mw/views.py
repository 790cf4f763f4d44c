"""Derived channels ("views") that recordings and the live Foxglove bridge add beside a port's own.

A message type may declare views with a classmethod ``foxglove_views()`` returning a list of
:class:`View`. Each view turns a sample of the port into one message on the channel ``<port><suffix>``, in
a schema Foxglove knows (from ``foxglove-sdk``), e.g. an image of an array field for the Image panel. The
middleware knows nothing of what the arrays mean: the types that do (``modules.messages``) declare their
views with the builders below.

A view that fails on a sample is counted and logged by its caller; the port's own channel goes on.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from tactile_mw.errors import DataError, RegistryError
from tactile_mw.messages import Frame, message_type

log = logging.getLogger("tactile_mw.views")


@dataclass(frozen=True)
class View:
    """One derived channel: topic ``port + suffix``, a schema and how a sample becomes its message."""

    suffix: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    render: Callable[[Frame], bytes]
    description: str = ""

    def topic(self, port: str) -> str:
        return port.rstrip("/") + self.suffix


def views_for(schema_name: str, version: int) -> list[View]:
    """The views the registered type of ``schema_name`` declares (none for a type unknown here)."""
    try:
        cls = message_type(schema_name)
    except RegistryError:
        return []
    declare = getattr(cls, "foxglove_views", None)
    if declare is None or cls.schema_version != version:
        return []
    views = list(declare())
    for view in views:
        if not isinstance(view, View) or not view.suffix.startswith("/"):
            raise RegistryError(f"{schema_name}.foxglove_views() must return View objects with a /suffix")
    return views


@functools.cache
def _colormap(name: str) -> np.ndarray:
    """256 RGB colours of a matplotlib colormap, as uint8."""
    from matplotlib import colormaps

    lut = colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3]
    return np.round(lut * 255).astype(np.uint8)


def heat_map(
    field: str,
    *,
    suffix: str = "/heatmap",
    vmin: float = 0.0,
    vmax: float | None = None,
    row_px: int = 8,
    column_px: int = 1,
    colormap: str = "inferno",
    description: str = "",
) -> View:
    """A ``foxglove.RawImage`` (rgb8) of the 2-D array ``field``: one pixel row band per array row.

    Values map linearly from ``vmin`` (darkest) to ``vmax`` (brightest; default: the dtype's largest
    value for integers, the sample's largest for floats). Each array element becomes ``row_px`` x
    ``column_px`` pixels, so a short axis stays visible in the Image panel.
    """
    from foxglove.messages import RawImage

    schema = RawImage.get_schema()
    _colormap(colormap)  # a wrong name fails here, and the first sample need not wait for matplotlib

    def render(frame: Frame) -> bytes:
        arr = frame.arrays.get(field)
        if arr is None or arr.ndim != 2:
            raise DataError(f"heat map of {field!r}: needs a 2-D array field, the sample has none")
        top = vmax
        if top is None:
            top = (
                float(np.iinfo(arr.dtype).max) if arr.dtype.kind in "iu" else float(np.nanmax(arr, initial=0))
            )
        span = top - vmin if top > vmin else 1.0
        scaled = np.nan_to_num((arr.astype(np.float64) - vmin) / span, nan=0.0, posinf=1.0, neginf=0.0)
        index = np.clip(np.round(scaled * 255), 0, 255).astype(np.intp)
        pixels = _colormap(colormap)[index]
        pixels = np.repeat(np.repeat(pixels, row_px, axis=0), column_px, axis=1)
        height, width = pixels.shape[:2]
        return image_message(frame.stamp, frame.schema, width, height, pixels.tobytes())

    return View(
        suffix=suffix,
        schema_name=schema.name,
        schema_encoding=schema.encoding,
        schema_data=bytes(schema.data),
        message_encoding="protobuf",
        render=render,
        description=description or f"heat map of {field} (rows down, columns across)",
    )


def image_message(stamp: float, frame_id: str, width: int, height: int, rgb: bytes) -> bytes:
    """A ``foxglove.RawImage`` of rgb8 pixels, encoded by ``foxglove-sdk``."""
    from foxglove.messages import RawImage, Timestamp

    image: Any = RawImage(
        timestamp=Timestamp.from_epoch_secs(stamp) if stamp > 0 else Timestamp(sec=0, nsec=0),
        frame_id=frame_id,
        width=width,
        height=height,
        encoding="rgb8",
        step=width * 3,
        data=rgb,
    )
    return bytes(image.encode())


@dataclass(frozen=True)
class ChannelSpec:
    """One channel of a port in a recording or on the live bridge: the port's own or one of its views."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    encode: Callable[[Frame], bytes]
    metadata: dict[str, str]
    view: bool = False

    def message(self, frame: Frame, who: str) -> bytes | None:
        """This channel's message for ``frame``. A view that cannot render it gives None, logged as
        ``who``'s; the port's own channel raises instead (its caller counts the sample as rejected)."""
        try:
            return self.encode(frame)
        except (DataError, ValueError, TypeError) as exc:
            if not self.view:
                raise
            log.warning("%s: %s got no message for a sample (%s)", who, self.topic, exc)
            return None


def port_channels(port: str, frame: Frame, key: str = "") -> list[ChannelSpec]:
    """The channels of ``port`` as its first sample ``frame`` shows it: its own JSON one, then its views."""
    from tactile_mw.schemas import message_bytes, plan_for_frame

    plan = plan_for_frame(frame)
    schema_id = f"{frame.schema}/{frame.version}"
    own_metadata = {"tmw_schema": schema_id}
    if key:
        own_metadata["tmw_key"] = key
    specs = [
        ChannelSpec(
            topic=port,
            schema_name=schema_id,
            schema_encoding="jsonschema",
            schema_data=plan.schema_bytes,
            message_encoding="json",
            encode=functools.partial(message_bytes, plan=plan),
            metadata=own_metadata,
        )
    ]
    for view in views_for(frame.schema, frame.version):
        specs.append(
            ChannelSpec(
                topic=view.topic(port),
                schema_name=view.schema_name,
                schema_encoding=view.schema_encoding,
                schema_data=view.schema_data,
                message_encoding=view.message_encoding,
                encode=view.render,
                metadata={"tmw_view_of": port, "tmw_schema": schema_id, "description": view.description},
                view=True,
            )
        )
    return specs
