"""CLI options whose defaults come from the library: the config dataclass (or function) is the one source.

:func:`add_option` adds an argparse option with ``default=`` read from a dataclass field's default
(or a function parameter's default), its ``type`` from that default's type (or the field's
annotation when the default is None), and the default formatted into the help text, so that
``--help`` shows the documented default without restating it.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from collections.abc import Callable

#: Attribute of every action :func:`add_option` built: ``(source, name, to_flag)`` (read by tests).
SOURCE_ATTR = "config_default_source"
#: Attribute of every action :func:`add_option` built: True where the flag parses to None when left out.
UNSET_ATTR = "config_default_unset"


def source_default(source, name: str):
    """The default of field ``name`` of dataclass ``source``, or of parameter ``name`` of callable ``source``."""
    if dataclasses.is_dataclass(source):
        f = {f.name: f for f in dataclasses.fields(source)}[name]
        if f.default is not dataclasses.MISSING:
            return f.default
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
        raise ValueError(f"{source.__name__}.{name} has no default")
    default = inspect.signature(source).parameters[name].default
    if default is inspect.Parameter.empty:
        raise ValueError(f"{source.__name__}({name}) has no default")
    return default


def format_default(value) -> str:
    """``value`` as a help text shows it: ``50``, ``1e-4``, ``0.1``, ``6``, ``320 180``, ``no``."""
    if isinstance(value, (tuple, list)):
        return " ".join(format_default(v) for v in value)
    if isinstance(value, float):
        plain = f"{value:g}"
        mantissa, _, exp = f"{value:e}".partition("e")
        mantissa = mantissa.rstrip("0").rstrip(".")
        sci = f"{mantissa}e{int(exp)}"
        return sci if len(sci) < len(plain) and float(sci) == value else plain
    return str(value)


def _annotated_type(source, name: str):
    """The non-None type of ``source``'s ``name`` annotation (``int | None`` -> ``int``), or None."""
    try:
        hint = typing.get_type_hints(source)[name] if dataclasses.is_dataclass(source) else \
            typing.get_type_hints(source).get(name)
    except Exception:  # noqa: BLE001 - unresolvable annotation: the caller must pass type=
        return None
    args = [a for a in typing.get_args(hint) if a is not type(None)] if isinstance(
        hint, types.UnionType) or typing.get_origin(hint) is typing.Union else [hint]
    return args[0] if len(args) == 1 and isinstance(args[0], type) else None


def add_option(group, source, name: str, flag: str, help: str | None = None, *,
               to_flag: Callable | None = None, unset: bool = False, **kwargs):
    """Add ``flag`` to ``group`` (a parser or argument group) with the default of ``source.name``.

    ``source`` is a dataclass (the field's default) or a function (the parameter's default);
    ``to_flag`` converts that default into the flag's units (e.g. seconds -> minutes). The default
    is formatted into ``help`` where it says ``{default}``, else appended as `` (DEFAULT)``; a None
    default is not shown. ``type`` comes from the default (elements of a tuple/list default, with
    ``nargs`` set to its length unless given) or from the annotation when the default is None; a
    False default makes a ``store_true`` flag. Other ``kwargs`` (``choices``, ``metavar``, ``dest``,
    ``type``...) go to ``add_argument``. Returns the argparse action (tagged with
    :data:`SOURCE_ATTR`); the option's ``dest`` is argparse's usual one from ``flag`` (not ``name``).
    ``unset=True``: the parsed default is None instead (the caller tells "left out" from "given", e.g.
    to keep a resumed run's saved value, and fills in the library default itself); the help text
    still shows the library default. Such actions are tagged with :data:`UNSET_ATTR`.
    """
    default = source_default(source, name)
    if to_flag is not None:
        default = to_flag(default)
    if default is False:
        kwargs.setdefault("action", "store_true")
    elif default is True and "action" not in kwargs:
        raise ValueError(f"{flag}: a True default needs an explicit action (e.g. a --no-... flag)")
    elif isinstance(default, (tuple, list)):
        kwargs.setdefault("nargs", len(default))
        if default:
            kwargs.setdefault("type", type(default[0]))
    elif default is not None:
        kwargs.setdefault("type", type(default))
    else:
        t = _annotated_type(source, name)
        if t is not None:
            kwargs.setdefault("type", t)
    if help is not None and default is not None and default is not False:
        text = format_default(default)
        help = help.replace("{default}", text) if "{default}" in help else f"{help} ({text})"
    action = group.add_argument(flag, default=None if unset else default, help=help, **kwargs)
    setattr(action, SOURCE_ATTR, (source, name, to_flag))
    setattr(action, UNSET_ATTR, bool(unset))
    return action
