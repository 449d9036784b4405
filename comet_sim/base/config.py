"""Configuration: plain dataclasses, loaded from TOML and validated at load.

Every scenario, hydraulic and controller setting in comet-sim is a frozen-ish
plain ``@dataclass``.  This module turns a mapping (parsed TOML or CLI
options) into such a dataclass, checking

* unknown keys (named, with the allowed keys listed),
* types (``float`` fields accept ints; ``bool`` is strict; NaN and inf are
  refused for every float),
* nested dataclasses (a TOML table per nested field),
* ranges, declared per field with :func:`field_range` metadata, or by a
  ``validate()`` method on the dataclass.

All problems raise :class:`ConfigError`, whose message names the field in
dotted form (``hydraulics.supply_pressure_mpa``) and the allowed range, so the
CLI can print it as one line and exit 2.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import sys
import types
import typing
from pathlib import Path
from typing import Any, Mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib


#: Line breaks and other control characters, escaped in messages (a quoted TOML key may hold them).
_ONE_LINE = {i: repr(chr(i))[1:-1] for i in (*range(32), 0x7f, 0x85, 0x2028, 0x2029)}


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    ``field`` holds the dotted name of the offending field (or "" for a
    document-level problem such as malformed TOML) and ``reason`` the message
    without it (for re-raising under another name). The message is always one
    line: control characters (from a quoted key, say) are escaped.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        self.reason = message
        super().__init__((f"{field}: {message}" if field else message).translate(_ONE_LINE))


def field_range(lo: float | None = None, hi: float | None = None, *,
                lo_open: bool = False, hi_open: bool = False,
                choices: tuple | None = None, help: str | None = None,
                table: str | None = None, key: str | None = None) -> dict:
    """Metadata for ``dataclasses.field(metadata=...)`` declaring an allowed range.

    ``lo_open``/``hi_open`` make the bound exclusive. ``choices`` restricts a
    value to a finite set (for names such as controller or gait). ``help`` is the
    one-line description (with units) that the command-line help and the generated
    docs show. ``table`` and ``key`` place a flat field in a TOML table of a scenario
    tree (``[gait] speed``; ``key`` defaults to the field name), see :func:`tree_to_flat`.
    """
    meta: dict[str, Any] = {"range": (lo, hi, lo_open, hi_open), "choices": choices}
    if help is not None:
        meta["help"] = help
    if table is not None:
        meta["table"] = table
    if key is not None:
        meta["key"] = key
    return meta


def copy_field(cls, name: str, *, default: Any = dataclasses.MISSING, **meta: Any) -> Any:
    """A ``dataclasses.field`` with the default and the range of field ``name`` of dataclass ``cls``.

    This keeps one range in one place when a scenario repeats a field of a part's
    configuration (the walk's ``speed`` is the gait's). ``default`` overrides the
    default; ``meta`` adds metadata (``help``, ``table``, ``key``).
    """
    src = {f.name: f for f in dataclasses.fields(cls)}[name]
    md = {**src.metadata, **{k: v for k, v in meta.items() if v is not None}}
    if default is not dataclasses.MISSING:
        return dataclasses.field(default=default, metadata=md)
    if src.default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=src.default_factory, metadata=md)
    return dataclasses.field(default=src.default, metadata=md)


def _placement(f: dataclasses.Field) -> tuple[str | None, str]:
    return f.metadata.get("table"), f.metadata.get("key") or f.name


def tree_to_flat(cls, data: Mapping[str, Any], origin: dict[str, str] | None = None) -> dict:
    """A scenario tree (TOML tables ``[gait]``, ``[plant]``...) as the flat keys of ``cls``.

    Flat keys (``speed = 0.1``) are accepted as they are: they are the aliases of the
    tree's keys (``[gait] speed = 0.1``). A table key that is also given flat, or an
    unknown key inside a table, raises :class:`ConfigError` naming ``table.key``. A
    top-level key whose name is both a table and a flat field (``controller = "pid"``
    beside ``[controller]``) is the flat field when its value is not a table (no table-named
    field takes a table). ``origin``,
    if given, is filled with each flat name's place in the document (``"gait.speed"``).
    """
    if not isinstance(data, Mapping):
        raise ConfigError("", f"expected a table, got {data!r}")
    tables: dict[str, dict[str, str]] = {}
    for f in dataclasses.fields(cls):
        tab, key = _placement(f)
        if tab is not None:
            tables.setdefault(tab, {})[key] = f.name
    out: dict[str, Any] = {}
    origin = {} if origin is None else origin
    for k, v in data.items():
        if k in tables and isinstance(v, Mapping):
            for ik, iv in v.items():
                name = tables[k].get(ik)
                if name is None:
                    raise ConfigError(f"{k}.{ik}", f"unknown key; allowed keys in [{k}]: "
                                                   f"{', '.join(sorted(tables[k]))}")
                if name in out:
                    raise ConfigError(f"{k}.{ik}", f"given twice (also as {origin[name]})")
                out[name], origin[name] = iv, f"{k}.{ik}"
        else:
            if k in out:
                raise ConfigError(k, f"given twice (also as {origin[k]})")
            out[k], origin[k] = v, k
    return out


def relabel(e: ConfigError, origin: Mapping[str, str]) -> ConfigError:
    """``e`` with its field named as the document wrote it (``plant.friction`` for ``friction``)."""
    head, sep, rest = e.field.partition(".")
    base, br, idx = head.partition("[")
    place = origin.get(base)
    if not place or place == base:
        return e
    name = place + (br + idx if br else "") + (sep + rest if sep else "")
    return ConfigError(name, e.reason)


def flat_to_tree(cls, flat: Mapping[str, Any]) -> dict:
    """The inverse of :func:`tree_to_flat`: flat keys of ``cls`` grouped into their tables."""
    tree: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in flat:
            continue
        tab, key = _placement(f)
        if tab is None:
            tree[f.name] = flat[f.name]
        else:
            tree.setdefault(tab, {})[key] = flat[f.name]
    return tree


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML form for {v!r}")


def toml_dumps(tree: Mapping[str, Any], comments: Mapping[str, str] | None = None) -> str:
    """A small TOML writer for configuration trees: scalars first, then ``[tables]``, then
    ``[[arrays of tables]]``. ``None`` (no TOML form) is written as a commented-out key.
    ``comments`` maps ``key`` or ``table.key`` to a trailing comment."""
    comments = comments or {}

    def line(path: str, k: str, v: Any) -> str:
        c = comments.get(path)
        tail = f"  # {c}" if c else ""
        if v is None:
            return f"# {k} = (not set){tail}"
        return f"{k} = {_toml_value(v)}{tail}"

    scal = [(k, v) for k, v in tree.items() if not isinstance(v, Mapping)
            and not (isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v))]
    tabs = [(k, v) for k, v in tree.items() if isinstance(v, Mapping)]
    arrs = [(k, v) for k, v in tree.items() if isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v)]
    out = [line(k, k, v) for k, v in scal]
    for name, tab in tabs:
        out += ["", f"[{name}]"] + [line(f"{name}.{k}", k, v) for k, v in tab.items()]
    for name, arr in arrs:
        for item in arr:
            out += ["", f"[[{name}]]"] + [line(f"{name}.{k}", k, v) for k, v in item.items()]
    return "\n".join(out) + "\n"


def field_units(cls) -> dict[str, str]:
    """Each field of dataclass ``cls`` whose help text names a unit, in its first ``[...]``
    (``"walking speed [m/s]"``), mapped to that unit: the one place a field's unit is written.
    A TOML table named in double brackets (``[[faults]]``) is not a unit."""
    import re
    out = {}
    for f in dataclasses.fields(cls):
        hit = re.search(r"(?<!\[)\[([^\[\]]+)\](?!\])", f.metadata.get("help") or "")
        if hit:
            out[f.name] = hit.group(1)
    return out


def _bound(x) -> str:
    """A range end as text: integers exactly (a seed's 2**63 - 1), other numbers with ``:g``."""
    return str(x) if isinstance(x, int) and not isinstance(x, bool) else f"{x:g}"


def describe_range(lo, hi, lo_open=False, hi_open=False) -> str:
    """Human text of an interval, e.g. ``(0, 1]`` or ``>= 0``."""
    if lo is not None and hi is not None:
        return f"{'(' if lo_open else '['}{_bound(lo)}, {_bound(hi)}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {_bound(lo)}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {_bound(hi)}"
    return "any finite value"


def check_range(name: str, value: float, lo=None, hi=None, *,
                lo_open: bool = False, hi_open: bool = False) -> float:
    """Raise :class:`ConfigError` unless ``value`` is finite and within the interval."""
    try:
        v = float(value)
    except OverflowError:                   # an integer beyond any float: outside every range
        v = math.inf
    except (TypeError, ValueError):
        raise ConfigError(name, f"expected a number, got {_short(value)}") from None
    bad = not math.isfinite(v)
    # an integer is compared as itself: float(2**63 - 1) rounds up past the seed's upper end
    x = value if isinstance(value, int) and not isinstance(value, bool) else v
    if not bad and lo is not None:
        bad = x <= lo if lo_open else x < lo
    if not bad and hi is not None:
        bad = x >= hi if hi_open else x > hi
    if bad:
        raise ConfigError(name, f"{_short(value)} is outside the allowed range "
                                f"{describe_range(lo, hi, lo_open, hi_open)}")
    return v


def _short(value, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (a 400-digit integer in an error line)."""
    try:
        text = repr(value)
    except ValueError:                      # an int beyond Python's str conversion limit
        return f"an integer of more than {sys.get_int_max_str_digits()} digits"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def allowed_text(meta: Mapping[str, Any]) -> str:
    """A field's allowed values as text: its own words (``allowed``: a range that depends on another
    field, a fault's value), its choices, or its range; "" where it declares none."""
    if meta.get("allowed"):
        return meta["allowed"]
    if meta.get("choices"):
        return ", ".join(map(str, meta["choices"]))
    rng = meta.get("range")
    if rng and any(b is not None for b in rng[:2]):
        return describe_range(*rng)
    return ""


def _allowed(meta: Mapping[str, Any]) -> str:
    """:func:`allowed_text` as an error says it (``allowed range [0, 1]``, ``allowed: a, b``)."""
    text = allowed_text(meta)
    if not text:
        return ""
    if meta.get("allowed"):
        return "allowed " + text
    return ("allowed: " if meta.get("choices") else "allowed range ") + text


def _check_choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ConfigError(name, f"unknown value {value!r}; allowed: {', '.join(map(str, choices))}")


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(name: str, tp, value):
    """Coerce a TOML value to the annotated field type or raise ConfigError."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args: Any = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        errors = []
        for a in args:
            try:
                return _coerce(name, a, value)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(name, f"expected {' or '.join(_type_name(a) for a in args)}, got {value!r}")
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(name, f"expected a table, got {value!r}")
        return from_dict(tp, value, prefix=name)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(name, f"expected true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(name, f"expected a number, got {_short(value)}")
        try:
            v = float(value)
        except OverflowError:
            v = math.inf
        if not math.isfinite(v):
            raise ConfigError(name, f"{_short(value)} is not a finite number")
        return v
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(name, f"expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(name, f"expected a string, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(name, f"expected a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            items = [_coerce(f"{name}[{i}]", args[0], v) for i, v in enumerate(value)]
        elif origin is tuple and args:
            if len(args) != len(value):
                raise ConfigError(name, f"expected {len(args)} items, got {len(value)}")
            items = [_coerce(f"{name}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value))]
        else:
            a = args[0] if args else typing.Any
            items = [_coerce(f"{name}[{i}]", a, v) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else list(items)
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(name, f"expected a table, got {value!r}")
        return dict(value)
    return value


def _plain(v: Any) -> Any:
    """``v`` with numpy scalars as their Python numbers and numpy arrays as lists, inside lists and
    tuples too (what a type check of a Python-built config compares)."""
    if type(v).__module__ == "numpy":
        return v.item() if getattr(v, "ndim", 1) == 0 else v.tolist()
    if isinstance(v, (list, tuple)):
        return type(v)(_plain(x) for x in v) if isinstance(v, list) or type(v) is tuple else v
    return v


def _coerce_field(name: str, tp, meta: Mapping[str, Any], value):
    """:func:`_coerce`, a wrong type's error saying what the field allows (its range or choices)."""
    try:
        return _coerce(name, tp, value)
    except ConfigError as e:
        allowed = _allowed(meta) if e.field == name else ""
        if allowed and "allowed" not in e.reason:
            raise ConfigError(e.field, f"{e.reason}; {allowed}") from None
        raise


def _check_bounds(name: str, meta: Mapping[str, Any], v) -> None:
    """A value (not None) against its field's choices and range (each item of a list or tuple)."""
    if meta.get("choices") is not None:
        _check_choice(name, v, meta["choices"])
    rng = meta.get("range")
    if rng and any(b is not None for b in rng[:2]):
        vals = v if isinstance(v, (tuple, list)) else (v,)
        for i, x in enumerate(vals):
            check_range(name if len(vals) == 1 else f"{name}[{i}]", x,
                        rng[0], rng[1], lo_open=rng[2], hi_open=rng[3])


def check_type(cls, name: str, value: Any) -> None:
    """ConfigError (naming ``name`` and its allowed values) unless ``value`` is of the type of field
    ``name`` of dataclass ``cls``, as a TOML value of it would be coerced (a numpy scalar as its
    Python number)."""
    fields, hints = _fields_and_hints(cls)
    if name in hints:
        _coerce_field(name, hints[name], fields[name].metadata if name in fields else {}, _plain(value))


def validate_fields(obj) -> None:
    """Check every field of a dataclass instance against its type (as a TOML value of it would be
    coerced: a text for a number, ``True`` for an integer or 2.5 for a count is refused) and its
    ``field_range`` metadata."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if v is not None:                   # None: a field not checked here (or an Optional one)
            check_type(type(obj), f.name, v)
            _check_bounds(f.name, f.metadata, v)


@functools.lru_cache(maxsize=32)
def _fields_and_hints(cls) -> tuple[dict, dict]:
    """(init fields by name, type hints) of dataclass ``cls``, resolved once per class."""
    return {f.name: f for f in dataclasses.fields(cls) if f.init}, typing.get_type_hints(cls)


def check_value(cls, name: str, value: Any, where: str | None = None) -> Any:
    """``value`` coerced to field ``name`` of dataclass ``cls`` and checked against that field's
    type, choices and range alone (not against the other fields: ``validate()`` does that);
    ConfigError naming ``where`` (default ``name``) otherwise. An unknown ``name`` is returned as
    given (the caller checks keys)."""
    fields, hints = _fields_and_hints(cls)
    if name not in fields:
        return value
    meta = fields[name].metadata
    try:
        v = _coerce_field(name, hints[name], meta, value)
        if v is not None:
            _check_bounds(name, meta, v)
    except ConfigError as e:
        if where is None or where == name:
            raise
        raise ConfigError(where + e.field[len(name):], e.reason) from None
    return v


def _validates_itself(cls) -> bool:
    """True for a dataclass whose ``__post_init__`` runs :func:`validate_fields` and ``validate()``
    (it declares so with a class attribute ``VALIDATES_ON_INIT = True``)."""
    return bool(getattr(cls, "VALIDATES_ON_INIT", False))


def as_config(cls, value, build=None):
    """``value`` if it is a ``cls`` (its fields and ``validate()`` checked again), else a ``cls`` built
    from a mapping of its keys by ``build`` (default :func:`from_dict`; ConfigError naming the key);
    TypeError for any other type."""
    if isinstance(value, cls):
        validate_fields(value)          # checked again: a field may have been set since it was built
        if hasattr(value, "validate"):
            value.validate()
        return value
    if isinstance(value, Mapping):
        return from_dict(cls, value) if build is None else build(value)
    raise TypeError(f"expected a {cls.__name__} or a mapping of its keys, got {type(value).__name__}")


def from_dict(cls, data: Mapping[str, Any], prefix: str = ""):
    """Build dataclass ``cls`` from a mapping, validating keys, types and ranges.

    Field names in errors are dotted from ``prefix``. After construction the
    instance's ``validate()`` method runs, if it has one, and any
    :class:`ConfigError` it raises is re-labelled with the prefix.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(prefix, f"expected a table, got {data!r}")
    fields, hints = _fields_and_hints(cls)
    dotted = (lambda k: f"{prefix}.{k}" if prefix else k)
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(dotted(unknown[0]),
                          f"unknown key; allowed keys: {', '.join(sorted(fields))}")
    kwargs = {k: _coerce_field(dotted(k), hints[k], fields[k].metadata, v)   # a wrong type says what it takes
              for k, v in data.items()}
    try:
        obj = cls(**kwargs)
        if not _validates_itself(cls):           # else __post_init__ has just done both checks
            validate_fields(obj)
            if hasattr(obj, "validate"):
                obj.validate()
    except ConfigError as e:
        if prefix and not e.field.startswith(prefix):
            raise ConfigError(dotted(e.field), e.reason) from None
        raise
    except TypeError as e:  # missing required fields
        raise ConfigError(prefix, str(e)) from None
    return obj


#: Largest configuration / sweep file read (bytes), and deepest nesting of tables and arrays.
MAX_TOML_BYTES = 1 << 20
MAX_TOML_DEPTH = 32


def _depth(v, limit: int, level: int = 0) -> int:
    """Nesting depth of parsed TOML (tables and arrays), counting no further than ``limit``."""
    if level > limit:
        return level
    if isinstance(v, dict):
        return max((_depth(x, limit, level + 1) for x in v.values()), default=level + 1)
    if isinstance(v, list):
        return max((_depth(x, limit, level + 1) for x in v), default=level + 1)
    return level


def _parse(text: str, where: str, field: str = "config") -> dict:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(field, f"malformed TOML{where}: {e}") from None
    except RecursionError:
        raise ConfigError(field, f"TOML nested too deeply{where} (allowed: {MAX_TOML_DEPTH} levels)") from None
    if _depth(doc, MAX_TOML_DEPTH) > MAX_TOML_DEPTH:
        raise ConfigError(field, f"TOML nested too deeply{where} (allowed: {MAX_TOML_DEPTH} levels)")
    return doc


def load_toml(path: str | Path, field: str = "config") -> dict:
    """Parse a TOML file into a dict; malformed TOML or an unreadable file is a ConfigError.

    Refused as well: anything but a regular file (a FIFO or a device would
    block or never end), a file over :data:`MAX_TOML_BYTES`, nesting deeper
    than :data:`MAX_TOML_DEPTH`.
    """
    import os
    import stat
    if isinstance(path, str) and not path.strip():
        raise ConfigError(field, f"an empty path {path!r}; give a TOML file")
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(field, f"file not found: {p}") from None
    except OSError as e:
        raise ConfigError(field, f"cannot read {p}: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(field, f"cannot read {p}: not a regular file")
        if st.st_size > MAX_TOML_BYTES:
            raise ConfigError(field, f"{p} is {st.st_size} bytes; allowed at most {MAX_TOML_BYTES}")
        with os.fdopen(fd, "rb", closefd=True) as fh:
            fd = -1                                 # closed by the file object
            data = fh.read(MAX_TOML_BYTES + 1)
    except OSError as e:
        raise ConfigError(field, f"cannot read {p}: {e.strerror or e}") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > MAX_TOML_BYTES:
        raise ConfigError(field, f"{p} is over {MAX_TOML_BYTES} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(field, f"cannot read {p}: not UTF-8 ({e.reason} at byte {e.start})") from None
    return _parse(text, f" in {p}", field)


def loads_toml(text: str) -> dict:
    """Parse TOML text; malformed TOML (or nesting deeper than :data:`MAX_TOML_DEPTH`) is a ConfigError."""
    return _parse(text, "")


def to_dict(obj) -> dict:
    """Dataclass (nested) -> plain dict of JSON/TOML-friendly values."""
    d = dataclasses.asdict(obj)

    def fix(v):
        if isinstance(v, dict):
            return {k: fix(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [fix(x) for x in v]
        return v
    return fix(d)
