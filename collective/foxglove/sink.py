"""Logging :class:`~collective.foxglove.channels.Out` messages to the Foxglove SDK's channels.

A channel is made the first time its topic is logged, in one SDK ``Context``: whatever
sinks that context has (an MCAP file, a WebSocket server) get every message.
"""

from __future__ import annotations

import json
from typing import Any, Callable

import foxglove
from foxglove.channels import FrameTransformsChannel, GridChannel, SceneUpdateChannel
from foxglove.messages import FrameTransforms, Grid, SceneUpdate

from collective.foxglove.channels import SCHEMAS, Out

_TYPED: dict[type, Callable[..., Any]] = {Grid: GridChannel, SceneUpdate: SceneUpdateChannel,
                                          FrameTransforms: FrameTransformsChannel}


class ChannelSink:
    """The channels of one SDK context, made as their topics first come."""

    def __init__(self, context: foxglove.Context) -> None:
        self.context = context
        self._channels: dict[str, Any] = {}

    def log(self, out: Out) -> None:
        channel = self._channels.get(out.topic)
        if channel is None:
            channel = self._channels[out.topic] = self._make(out)
        if isinstance(out.message, dict):
            # Our own dump: strict JSON (no NaN), which the SDK's would not promise.
            channel.log(json.dumps(out.message, allow_nan=False, separators=(",", ":")).encode(),
                        log_time=out.log_time)
        else:
            channel.log(out.message, log_time=out.log_time)

    def log_all(self, outs: list[Out]) -> None:
        for out in outs:
            self.log(out)

    def _make(self, out: Out) -> Any:
        typed = _TYPED.get(type(out.message))
        if typed is not None:
            return typed(out.topic, context=self.context)
        if out.schema is None:
            raise ValueError(f"{out.topic}: a JSON message needs a schema name")
        schema = SCHEMAS[out.schema]
        return foxglove.Channel(out.topic, message_encoding="json", context=self.context, schema=foxglove.Schema(
            name=out.schema, encoding="jsonschema", data=json.dumps(schema).encode() if schema else b""))
