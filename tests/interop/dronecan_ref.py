#!/usr/bin/env python3
"""Reference oracle for DroneCAN interop tests, built on pydronecan (PyPI `dronecan`).

The Rust test suite starts this script as a subprocess (e.g. with
/tmp/dcvenv/bin/python), writes one JSON object per line on stdin and reads
exactly one JSON object per line from stdout (flushed after every line). It
keeps running until EOF. Errors are reported per line as {"error": "..."};
the script never exits because of a bad request.

Requests
--------
1. encode
   {"op":"encode","type":"uavcan.equipment.actuator.ArrayCommand",
    "fields":{"commands":[{"actuator_id":1,"command_type":1,"command_value":0.25}]},
    "source_node":10,"transfer_id":3,"priority":20,"service":null}
   For a service: "service": {"dest_node": 5, "request": true}
   (request=true -> request part, false -> response part).
   Optional "discriminator" (int) for anonymous messages (source_node 0).
   -> {"frames":["0C03F20A#8103...", ...], "decoded": {...}}
   Frames come from pydronecan's Transfer(...).to_frames(); "decoded" is
   pydronecan's own Transfer().from_frames() of those frames (re-parsed from
   the hex strings).

2. decode
   {"op":"decode","frames":["0C03F20A#8103...", ...]}   (one whole transfer)
   -> {"type":"uavcan....","service":null | {"dest_node":N,"request":bool},
       "source_node":N,"transfer_id":N,"priority":N,"fields":{...}}
   or {"error":"..."} if pydronecan rejects the frames (CRC, toggle, ...).

3. signature
   {"op":"signature","type":"uavcan.equipment.actuator.Status"}
   -> {"data_type_id":1011,"signature":"0x<16 uppercase hex digits>",
       "kind":"message"|"service"}

Frame text format: 8 uppercase hex digits of the 29-bit CAN ID, '#', the data
bytes as uppercase hex (input is accepted in any case).

Field JSON conventions (same for input and output)
--------------------------------------------------
* keys are DSDL field names; void fields never appear;
* nested compound types are objects, arrays (static or dynamic) are lists;
* primitives are numbers (bool fields are output as 0/1; true/false accepted);
* exception: GetNodeInfo response `name` (uint8[<=80]) is a JSON string
  (UTF-8); on output it falls back to a list of ints if not valid UTF-8;
* non-finite floats are output as null; on input, null / "nan" / "inf" /
  "-inf" are accepted for float fields;
* unions (none in the tested types) are objects with exactly one key;
* a field absent from the input keeps pydronecan's default (0 / empty);
  unknown field names are an error.
"""

import json
import math
import sys

# Importing dronecan loads the bundled DSDL; make sure nothing it might print
# ends up on our protocol stream.
_real_stdout = sys.stdout
sys.stdout = sys.stderr
try:
    import dronecan
    from dronecan import dsdl
    from dronecan.transport import (ArrayValue, CompoundValue, Frame,
                                    PrimitiveValue, Transfer)
finally:
    sys.stdout = _real_stdout

PT = dsdl.PrimitiveType
CT = dsdl.CompoundType

# (type full name, mode) -> top-level uint8 array fields represented as strings
STRING_FIELDS = {
    ("uavcan.protocol.GetNodeInfo", "response"): {"name"},
    ("uavcan.protocol.debug.KeyValue", None): {"key"},
}


class RequestError(Exception):
    pass


# ----------------------------------------------------------------- helpers

def lookup_type(name):
    if not isinstance(name, str):
        raise RequestError("'type' must be a string")
    dtype = dronecan.TYPENAMES.get(name)
    if dtype is None:
        raise RequestError("unknown type %r" % name)
    return dtype


def public_fields(obj):
    """(name, value object) pairs of a CompoundValue, voids skipped."""
    # noinspection PyProtectedMember
    return [(k, v) for k, v in obj._fields.items() if not k.startswith("_void_")]


def string_fields_of(obj):
    # noinspection PyProtectedMember
    return STRING_FIELDS.get((obj._type.full_name, obj._mode), set())


# ------------------------------------------------------------ JSON -> value

def convert_primitive_in(ptype, value, path):
    kind = ptype.kind
    if kind == PT.KIND_BOOLEAN:
        if isinstance(value, bool) or (isinstance(value, int) and value in (0, 1)):
            return bool(value)
        raise RequestError("%s: expected bool or 0/1, got %r" % (path, value))
    if kind in (PT.KIND_UNSIGNED_INT, PT.KIND_SIGNED_INT):
        if isinstance(value, bool):
            return int(value)
        if isinstance(value, int):
            return value
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            return int(value)
        raise RequestError("%s: expected integer, got %r" % (path, value))
    if kind == PT.KIND_FLOAT:
        if value is None:
            return float("nan")
        if isinstance(value, bool):
            raise RequestError("%s: expected number, got %r" % (path, value))
        if isinstance(value, (int, float)):
            return float(value)
        if isinstance(value, str) and value.strip().lower() in (
                "nan", "inf", "+inf", "-inf", "infinity", "+infinity", "-infinity"):
            return float(value)
        raise RequestError("%s: expected number, got %r" % (path, value))
    raise RequestError("%s: unsupported primitive kind %r" % (path, kind))


def build_array_items(arr, value, path, as_string):
    """Python list (or str) suitable for CompoundValue.__setattr__ on an array."""
    atype = arr._type  # noqa  (protected access is how pydronecan exposes it)
    if isinstance(value, str):
        if as_string or atype.is_string_like:
            return value
        raise RequestError("%s: expected a list, got a string" % path)
    if not isinstance(value, list):
        raise RequestError("%s: expected a list, got %r" % (path, value))
    if len(value) > atype.max_size:
        raise RequestError("%s: %d items exceed max size %d" % (path, len(value), atype.max_size))
    vtype = atype.value_type
    items = []
    for i, item in enumerate(value):
        ipath = "%s[%d]" % (path, i)
        if isinstance(vtype, dsdl.PrimitiveType):
            items.append(convert_primitive_in(vtype, item, ipath))
        elif isinstance(vtype, dsdl.CompoundType):
            sub = arr.new_item()
            fill_compound(sub, item, ipath)
            items.append(sub)
        else:
            raise RequestError("%s: nested arrays are not supported" % ipath)
    return items


def fill_compound(obj, fields, path="fields"):
    if fields is None:
        fields = {}
    if not isinstance(fields, dict):
        raise RequestError("%s: expected an object, got %r" % (path, fields))
    known = dict(public_fields(obj))
    for name in fields:
        if name not in known:
            raise RequestError("%s: unknown field %r for %s (known: %s)"
                               % (path, name, obj._type.full_name, ", ".join(known)))
    if obj._is_union and len(fields) > 1:
        raise RequestError("%s: union %s takes exactly one field" % (path, obj._type.full_name))
    strings = string_fields_of(obj)
    for name, value in fields.items():
        fpath = "%s.%s" % (path, name)
        holder = known[name]
        if isinstance(holder, PrimitiveValue):
            setattr(obj, name, convert_primitive_in(holder._type, value, fpath))
        elif isinstance(holder, ArrayValue):
            setattr(obj, name, build_array_items(holder, value, fpath, name in strings))
        elif isinstance(holder, CompoundValue):
            # getattr returns the nested CompoundValue itself (and selects the
            # union field if obj is a union); fill it in place.
            fill_compound(getattr(obj, name), value, fpath)
        else:
            raise RequestError("%s: unsupported field kind" % fpath)


# ------------------------------------------------------------ value -> JSON

def primitive_out(ptype, value):
    if value is None:
        return None
    if ptype.kind == PT.KIND_BOOLEAN:
        return 1 if value else 0
    if ptype.kind == PT.KIND_FLOAT:
        value = float(value)
        return value if math.isfinite(value) else None
    return int(value)


def array_out(arr, as_string):
    vtype = arr._type.value_type
    if isinstance(vtype, dsdl.PrimitiveType):
        values = [primitive_out(vtype, v) for v in arr]
        if as_string:
            try:
                return bytes(bytearray(values)).decode("utf-8")
            except (UnicodeDecodeError, ValueError, TypeError):
                return values
        return values
    if isinstance(vtype, dsdl.CompoundType):
        return [compound_out(v) for v in arr]
    raise RequestError("nested arrays are not supported")


def compound_out(obj):
    items = public_fields(obj)
    if obj._is_union:
        active = obj._union_field or (items[0][0] if items else None)
        items = [(k, v) for k, v in items if k == active]
    strings = string_fields_of(obj)
    out = {}
    for name, holder in items:
        if isinstance(holder, PrimitiveValue):
            out[name] = primitive_out(holder._type, holder.value)
        elif isinstance(holder, ArrayValue):
            out[name] = array_out(holder, name in strings)
        elif isinstance(holder, CompoundValue):
            out[name] = compound_out(holder)
    return out


# ------------------------------------------------------------------ frames

def frame_to_text(frame):
    return "%08X#%s" % (frame.message_id & 0x1FFFFFFF, bytes(frame.bytes).hex().upper())


def frame_from_text(text):
    if not isinstance(text, str) or "#" not in text:
        raise RequestError("bad frame %r: expected 'IIIIIIII#DATA'" % (text,))
    ident, _, data = text.strip().partition("#")
    try:
        can_id = int(ident, 16)
        payload = bytes.fromhex(data)
    except ValueError:
        raise RequestError("bad frame %r: invalid hex" % (text,))
    if not 0 <= can_id <= 0x1FFFFFFF:
        raise RequestError("bad frame %r: CAN ID exceeds 29 bits" % (text,))
    if len(payload) == 0:
        raise RequestError("bad frame %r: no data (tail byte missing)" % (text,))
    if len(payload) > 8:
        raise RequestError("bad frame %r: more than 8 data bytes" % (text,))
    return Frame(can_id, payload)


def transfer_from_texts(texts):
    if not isinstance(texts, list) or not texts:
        raise RequestError("'frames' must be a non-empty list")
    frames = [frame_from_text(t) for t in texts]
    transfer = Transfer()
    transfer.from_frames(frames)
    return transfer


# ------------------------------------------------------------------- ops

def op_encode(req):
    dtype = lookup_type(req.get("type"))
    service = req.get("service")
    if dtype.kind == CT.KIND_SERVICE:
        if not isinstance(service, dict):
            raise RequestError("%s is a service: 'service' must be "
                               "{\"dest_node\":N,\"request\":bool}" % dtype.full_name)
        request = bool(service.get("request"))
        dest = service.get("dest_node")
        if not isinstance(dest, int):
            raise RequestError("'service.dest_node' must be an integer")
        payload = dtype.Request() if request else dtype.Response()
    else:
        if service is not None:
            raise RequestError("%s is a message: 'service' must be null" % dtype.full_name)
        payload = dtype()
    fill_compound(payload, req.get("fields") or {})

    kwargs = dict(
        payload=payload,
        transfer_id=int(req.get("transfer_id", 0)),
        source_node_id=int(req.get("source_node", 0)),
        transfer_priority=int(req.get("priority", Transfer.DEFAULT_TRANSFER_PRIORITY)),
    )
    if dtype.kind == CT.KIND_SERVICE:
        kwargs.update(dest_node_id=dest, service_not_message=True,
                      request_not_response=request)
    if req.get("discriminator") is not None:
        kwargs["discriminator"] = int(req["discriminator"])
    transfer = Transfer(**kwargs)
    texts = [frame_to_text(f) for f in transfer.to_frames()]

    decoded = transfer_from_texts(texts)
    return {"frames": texts, "decoded": compound_out(decoded.payload)}


def op_decode(req):
    t = transfer_from_texts(req.get("frames"))
    service = None
    if t.service_not_message:
        service = {"dest_node": t.dest_node_id, "request": bool(t.request_not_response)}
    return {
        "type": t.payload._type.full_name,
        "service": service,
        "source_node": t.source_node_id,
        "transfer_id": t.transfer_id,
        "priority": t.transfer_priority,
        "fields": compound_out(t.payload),
    }


def op_signature(req):
    dtype = lookup_type(req.get("type"))
    return {
        "data_type_id": dtype.default_dtid,
        "signature": "0x%016X" % dtype.get_data_type_signature(),
        "kind": "service" if dtype.kind == CT.KIND_SERVICE else "message",
    }


OPS = {"encode": op_encode, "decode": op_decode, "signature": op_signature}


def handle_line(line):
    try:
        req = json.loads(line)
    except ValueError as ex:
        return {"error": "invalid JSON: %s" % ex}
    if not isinstance(req, dict):
        return {"error": "request must be a JSON object"}
    op = OPS.get(req.get("op"))
    if op is None:
        return {"error": "unknown op %r (expected one of %s)" % (req.get("op"), ", ".join(OPS))}
    try:
        return op(req)
    except AssertionError as ex:  # pydronecan's Transfer.message_id uses bare asserts
        return {"error": "AssertionError in pydronecan: %s (node IDs out of range, or "
                         "source_node 0 without 'discriminator'?)" % (str(ex) or "no message")}
    except Exception as ex:  # pydronecan raises all sorts; never die on one line
        return {"error": "%s: %s" % (type(ex).__name__, ex)}


def main():
    stdin, stdout = sys.stdin, sys.stdout
    while True:
        line = stdin.readline()
        if not line:
            break
        if line.strip():
            reply = handle_line(line)
        else:
            reply = {"error": "empty line"}
        try:
            text = json.dumps(reply, allow_nan=False)
        except (ValueError, TypeError) as ex:
            text = json.dumps({"error": "could not serialise reply: %s" % ex})
        stdout.write(text + "\n")
        stdout.flush()


if __name__ == "__main__":
    main()
