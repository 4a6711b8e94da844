"""argparse options generated from the stage specs (tubemesh.options): help text, defaults,
choices and the range check, so the CLI writes none of them itself."""
from __future__ import annotations

import dataclasses

from ..options import check_option, help_text


def _field(spec, name) -> dataclasses.Field:
    return next(f for f in dataclasses.fields(spec) if f.name == name)


def add_options(parser, spec, names, defaults=None):
    """Add the options `names` (field names of spec) to an argparse parser, under their
    metadata["cli"] flag; the value lands in args.<field name>. defaults: {name: value} for a
    command whose default differs from the spec's (the demo's order 3)."""
    defaults = defaults or {}
    for name in names:
        f = _field(spec, name)
        flag, default = f.metadata["cli"], defaults.get(name, f.default)
        kw = {"dest": f.name, "help": help_text(f, default)}
        if isinstance(f.default, bool) and default:  # a switch that turns the option off (--no-...)
            parser.add_argument(flag, action="store_false", default=default, **{**kw, "help": f"turn off {kw['help']}"})
            continue
        if isinstance(f.default, bool):             # a switch that turns it on (--repair)
            parser.add_argument(flag, action="store_true", default=default, **kw)
            continue
        if f.metadata["choices"] is not None:
            kw["choices"] = f.metadata["choices"]
        elif "str" in str(f.type):
            kw["type"] = str
        else:
            kw["type"] = int if f.metadata["integer"] else float
        if f.metadata["components"] > 1:            # N, or one per component
            kw["nargs"] = "+"
        parser.add_argument(flag, default=default, **kw)


def check_options(args, spec, names):
    """Refuse (InputError, exit 2) an option outside its spec's range, naming its flag."""
    for name in names:
        f = _field(spec, name)
        value = getattr(args, f.name)
        if isinstance(value, list):
            value = value[0] if len(value) == 1 else tuple(value)
        check_option(f, value, label=f.metadata["cli"])


def options_of(args, spec, names) -> dict:
    """{field name: value} of the options `names` as parsed (lists of one element unpacked)."""
    out = {}
    for name in names:
        value = getattr(args, name)
        out[name] = (value[0] if len(value) == 1 else tuple(value)) if isinstance(value, list) else value
    return out
