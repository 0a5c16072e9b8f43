"""JSON Schemas of Foxglove's well-known messages, derived from what ``foxglove-sdk`` ships.

The SDK ships its schemas (``foxglove.messages.<Name>.get_schema()``) as protobuf
``FileDescriptorSet``\\ s only: no JSON Schema file is in the wheel. The recording's messages are
JSON, so this module renders a descriptor as the JSON Schema Foxglove publishes for the same
message, by Foxglove's JSON conventions: a ``google.protobuf.Timestamp`` is ``{"sec", "nsec"}``
(title ``time``), a ``Duration`` likewise (title ``duration``), ``bytes`` is a base64 string
(``contentEncoding: base64``, what Foxglove decodes images by), an enum is its integer value
(``oneOf`` of ``const``\\ s), unsigned integers have ``minimum: 0``, and every field of a message
is required. Fixed array lengths (``CameraCalibration.K`` has 9) are not in a descriptor and so
not in these schemas.

``strict=True`` also forbids unknown fields, requires ``sec``/``nsec`` and holds base64 strings
to RFC 4648's standard alphabet (a ``pattern``: JSON Schema validators only annotate
``contentEncoding``): what the tests validate recorded messages against, so a misspelt field
or URL-safe base64 fails instead of being ignored.
"""

from __future__ import annotations

import copy
import functools

_TIME = "google.protobuf.Timestamp"
_DURATION = "google.protobuf.Duration"

# descriptor field types (google/protobuf/descriptor.proto, FieldDescriptorProto.Type)
_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _FIXED64, _FIXED32, _BOOL, _STRING = 1, 2, 3, 4, 5, 6, 7, 8, 9
_MESSAGE, _BYTES, _UINT32, _ENUM, _SFIXED32, _SFIXED64, _SINT32, _SINT64 = 11, 12, 13, 14, 15, 16, 17, 18
_REPEATED = 3
_UNSIGNED = {_UINT64, _FIXED64, _FIXED32, _UINT32}
_INTEGERS = {_INT64, _UINT64, _INT32, _FIXED64, _FIXED32, _UINT32, _SFIXED32, _SFIXED64, _SINT32, _SINT64}


#: RFC 4648 section 4 base64 (standard alphabet, padded): what ``contentEncoding: base64`` means
STANDARD_BASE64_PATTERN = r"^(?:[A-Za-z0-9+/]{4})*(?:[A-Za-z0-9+/]{2}==|[A-Za-z0-9+/]{3}=)?$"


class FoxgloveSchemaError(LookupError):
    """A name that is not one of the SDK's well-known messages."""


def sdk_version() -> str:
    """The installed ``foxglove-sdk`` version (what the schemas come from)."""
    from importlib.metadata import version

    return version("foxglove-sdk")


def _descriptors(schema_name: str):
    """``(message descriptors by full name, enum descriptors by full name)`` of one SDK schema."""
    import foxglove.messages as fm
    from google.protobuf import descriptor_pb2

    short = schema_name.removeprefix("foxglove.")
    cls = getattr(fm, short, None)
    if not schema_name.startswith("foxglove.") or cls is None or not hasattr(cls, "get_schema"):
        raise FoxgloveSchemaError(f"{schema_name!r} is not a well-known message of foxglove-sdk {sdk_version()}")
    schema = cls.get_schema()
    if schema.encoding != "protobuf":
        raise FoxgloveSchemaError(f"foxglove-sdk {sdk_version()} ships {schema_name} as {schema.encoding!r}, not protobuf")
    files = descriptor_pb2.FileDescriptorSet.FromString(bytes(schema.data))
    messages: dict[str, object] = {}
    enums: dict[str, object] = {}

    def walk(prefix: str, message_types, enum_types) -> None:
        for e in enum_types:
            enums[f"{prefix}.{e.name}"] = e
        for msg in message_types:
            full = f"{prefix}.{msg.name}"
            messages[full] = msg
            walk(full, msg.nested_type, msg.enum_type)

    for f in files.file:
        walk(f.package, f.message_type, f.enum_type)
    if schema_name not in messages:
        raise FoxgloveSchemaError(f"foxglove-sdk's descriptor for {schema_name} does not define it")
    return messages, enums


def _time(title: str, *, signed_sec: bool, strict: bool) -> dict:
    sec: dict = {"type": "integer"} if signed_sec else {"type": "integer", "minimum": 0}
    out: dict = {
        "type": "object",
        "title": title,
        "properties": {"sec": sec, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
    }
    if strict:
        out["required"] = ["sec", "nsec"]
        out["additionalProperties"] = False
    return out


def _field(field, messages: dict, enums: dict, strict: bool) -> dict:
    t = field.type
    if t == _MESSAGE:
        name = field.type_name.lstrip(".")
        if name == _TIME:
            out = _time("time", signed_sec=False, strict=strict)
        elif name == _DURATION:
            out = _time("duration", signed_sec=True, strict=strict)
        else:
            out = _message(name, messages, enums, strict)
    elif t == _ENUM:
        name = field.type_name.lstrip(".")
        out = {"title": name, "oneOf": [{"title": v.name, "const": v.number} for v in enums[name].value]}
    elif t == _BYTES:
        out = {"type": "string", "contentEncoding": "base64"}
        if strict:
            out["pattern"] = STANDARD_BASE64_PATTERN
    elif t == _STRING:
        out = {"type": "string"}
    elif t == _BOOL:
        out = {"type": "boolean"}
    elif t in (_DOUBLE, _FLOAT):
        out = {"type": "number"}
    elif t in _INTEGERS:
        out = {"type": "integer", "minimum": 0} if t in _UNSIGNED else {"type": "integer"}
    else:
        raise FoxgloveSchemaError(f"field {field.name}: protobuf type {t} has no JSON mapping here")
    if field.label == _REPEATED:
        return {"type": "array", "items": out}
    return out


def _message(name: str, messages: dict, enums: dict, strict: bool) -> dict:
    msg = messages[name]
    out: dict = {
        "title": name,
        "type": "object",
        "properties": {f.name: _field(f, messages, enums, strict) for f in msg.field},
        "required": [f.name for f in msg.field if not f.proto3_optional],
    }
    if strict:
        out["additionalProperties"] = False
    return out


@functools.lru_cache(maxsize=None)
def _cached(schema_name: str, strict: bool) -> dict:
    messages, enums = _descriptors(schema_name)
    out = _message(schema_name, messages, enums, strict)
    out["$comment"] = f"derived from the protobuf descriptor of foxglove-sdk {sdk_version()}"
    return out


def json_schema(schema_name: str, *, strict: bool = False) -> dict:
    """The JSON Schema of ``foxglove.<Name>`` (a fresh copy: callers may change it)."""
    return copy.deepcopy(_cached(schema_name, strict))
