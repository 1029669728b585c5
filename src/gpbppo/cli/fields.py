"""``PPOConfig``'s fields as the command line sees them, and the one grammar for their values.

The fields (name, type, default, docstring) are read from the source of ``ppo/config.py`` with
``ast``, not by importing it: the config module pulls in JAX, and ``gpbppo --help`` must not.
``tests/test_cli_fields.py`` checks that what is read here is exactly ``dataclasses.fields``.

Grammar of a value (``--set FIELD=VALUE``, each value of ``--grid FIELD=V1,V2``, and the flags
that set config fields):

=================================  ==========================================================
field type                         accepted text
=================================  ==========================================================
``int``                            ``64``, ``9_000_000``, ``9e6`` (integral, at most 2^31 - 1
                                   or the field's ``LIMITS`` entry); >= 1 for the fields in
                                   ``config.POSITIVE_INTS``
``float``                          ``3e-4``, ``0.99``, ``1`` (finite; > 0 for the fields in
                                   ``ABOVE_ZERO``)
``bool``                           ``true`` or ``false`` (any case), nothing else
``str``                            the text as written (``sampling=0.05`` is the string "0.05")
``tuple[int, ...]``                ``[64,64]``, ``64x64`` or ``64`` (one layer); at most
                                   ``MAX_LAYERS`` entries, each within the field's limit
``tuple[float, ...] | None``       ``[0.7,0.3]``, ``0.7x0.3`` or ``none``
=================================  ==========================================================

A value that does not parse is refused with one line naming the option, the field, the value
and the expected type (a ``ValueError``, which ``gpbppo`` prints and exits 2 on).
"""

from __future__ import annotations

import argparse
import ast
import math
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

CONFIG_SOURCE = Path(__file__).resolve().parent.parent / "ppo" / "config.py"
SCALARS = ("int", "float", "bool", "str")
NONE_WORDS = ("none", "null")
USAGE = {"--set": "FIELD=VALUE", "--grid": "FIELD=V1,V2,..."}
MAX_INT = 2**31 - 1  # JAX's int32 counters and shapes
# memory guards: the fields that size the rollout buffers (num_envs x num_steps observations,
# 4 M at these limits) and the network (a dense layer's width); a typo such as num_envs=1e9
# is refused here, with the limit in the message, instead of asking for terabytes
LIMITS = {
    "num_envs": 4096,
    "num_steps": 1024,
    "num_epochs": 1000,
    "num_minibatches": 4096,
    "trunk_features": 8192,
    "head_features": 8192,
    "conv_features": 1024,
    "mlp_features": 8192,
    "relabel_preferences": 64,  # each one adds a pass of the network over the whole batch
}
MAX_LAYERS = 16
# floats whose 0 is degenerate: a learning rate or a gradient-norm clip of 0 trains nothing
ABOVE_ZERO = ("learning_rate", "max_grad_norm")


@dataclass(frozen=True)
class ConfigField:
    """One ``PPOConfig`` field: ``kind`` is a scalar type name or ``"tuple"`` (of ``element``),
    ``optional`` whether ``None`` is allowed; ``doc`` is the field's docstring, on one line."""

    name: str
    kind: str
    default: Any
    doc: str
    element: str | None = None
    optional: bool = False
    positive: bool = False
    maximum: int | None = None  # ints and int tuples: the largest value (entry) accepted
    above_zero: bool = False  # floats: must be > 0

    @property
    def expected(self) -> str:
        """What a value must look like, for help and error messages."""
        if self.kind == "tuple":
            words = "integers" if self.element == "int" else "numbers"
            example = "[64,64] or 64x64" if self.element == "int" else "[0.7,0.3]"
            text = f"a tuple of {words} such as {example}"
            return f"none or {text}" if self.optional else text
        text = {
            "int": "a positive integer" if self.positive else "an integer",
            "float": "a finite number > 0" if self.above_zero else "a finite number",
            "bool": "true or false",
            "str": "a string",
        }[self.kind]
        return f"none or {text}" if self.optional else text

    @property
    def metavar(self) -> str:
        return {"tuple": "TUPLE", "int": "INT", "float": "FLOAT", "bool": "BOOL"}.get(
            self.kind, "TEXT"
        )

    def parse(self, text: str) -> Any:
        """``text`` as a value of this field; ``ValueError("expected ..., got ...")`` if not."""
        stripped = text.strip()
        if self.optional and stripped.lower() in NONE_WORDS:
            return None
        try:
            if self.kind == "tuple":
                value = tuple(_scalar(self.element, item) for item in _tuple_items(stripped))
                entries = value
            else:
                value = _scalar(self.kind, text if self.kind == "str" else stripped)
                entries = (value,)
        except ValueError:
            raise ValueError(f"expected {self.expected}, got {text!r}") from None
        if self.kind not in ("int", "float", "tuple"):
            return value
        if (self.positive and value < 1) or (self.above_zero and value <= 0):
            raise ValueError(f"expected {self.expected}, got {text!r}")
        if self.maximum is not None and any(abs(v) > self.maximum for v in entries):
            each = "each entry " if self.kind == "tuple" else ""
            raise ValueError(
                f"expected {self.expected}, {each}at most {self.maximum:,} (a memory guard), "
                f"got {text!r}"
            )
        if len(entries) > MAX_LAYERS:
            raise ValueError(
                f"expected {self.expected} of at most {MAX_LAYERS} entries, got {text!r}"
            )
        return value

    def format(self, value: Any) -> str:
        """``value`` written in the grammar that ``parse`` reads back."""
        if value is None:
            return "none"
        if isinstance(value, bool):
            return str(value).lower()
        if isinstance(value, tuple):
            return "[" + ",".join(str(v) for v in value) + "]"
        return str(value)

    def help(self, default: Any = None, note: str | None = None) -> str:
        """Help text: the docstring, then the default (the dataclass's unless given)."""
        shown = self.default if default is None else default
        text = self.doc + (f" ({note})" if note else "") + f" (default: {self.format(shown)})"
        return text.replace("%", "%%")  # argparse formats help with %


def _scalar(kind: str, text: str) -> Any:
    if kind == "str":
        return text
    if kind == "bool":
        if text.lower() not in ("true", "false"):
            raise ValueError(text)
        return text.lower() == "true"
    if kind == "int":
        try:
            value = int(text)
        except ValueError:
            number = float(text)  # 9e6: an integer written as a float
            if not math.isfinite(number) or number != int(number):
                raise ValueError(text) from None
            value = int(number)
        return value  # 1e20 is an integer too: ConfigField.parse checks it against its limit
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


def _tuple_items(text: str) -> list[str]:
    """``"[64,64]"``, ``"(64, 64)"``, ``"64x64"``, ``"64"`` -> ``["64", "64"]``."""
    if text[:1] in "[(" and text[-1:] == {"[": "]", "(": ")"}.get(text[:1]):
        inner = text[1:-1].strip()
        return [item.strip() for item in inner.split(",")] if inner else []
    if not text:
        raise ValueError(text)
    return [item.strip() for item in text.split("x")]


# ------------------------------------------------------------- reading config.py
def _kind(annotation: ast.expr) -> tuple[str, str | None, bool]:
    """An annotation -> ``(kind, element, optional)``; ``ValueError`` for a type the grammar
    has no syntax for (add it here and to the table above)."""
    if (
        isinstance(annotation, ast.BinOp)
        and isinstance(annotation.op, ast.BitOr)
        and isinstance(annotation.right, ast.Constant)
        and annotation.right.value is None
    ):
        kind, element, _ = _kind(annotation.left)
        return kind, element, True
    if isinstance(annotation, ast.Name) and annotation.id in SCALARS:
        return annotation.id, None, False
    if (
        isinstance(annotation, ast.Subscript)
        and isinstance(annotation.value, ast.Name)
        and annotation.value.id == "tuple"
        and isinstance(annotation.slice, ast.Tuple)
        and len(annotation.slice.elts) == 2
        and isinstance(annotation.slice.elts[0], ast.Name)
        and annotation.slice.elts[0].id in ("int", "float")
        and isinstance(annotation.slice.elts[1], ast.Constant)
        and annotation.slice.elts[1].value is Ellipsis
    ):
        return "tuple", annotation.slice.elts[0].id, False
    raise ValueError(f"no command-line syntax for the config type {ast.unparse(annotation)}")


def _one_line(doc: str) -> str:
    """A field docstring as help text: whitespace collapsed, ``code`` marks dropped."""
    return re.sub(r"\s+", " ", doc.replace("``", "")).strip()


@cache
def config_fields() -> dict[str, ConfigField]:
    """``PPOConfig``'s fields in declaration order, read from ``ppo/config.py``'s source."""
    module = ast.parse(CONFIG_SOURCE.read_text(encoding="utf-8"))
    positive: tuple[str, ...] = ()
    body: list[ast.stmt] = []
    for node in module.body:
        if isinstance(node, ast.Assign) and [ast.unparse(t) for t in node.targets] == [
            "POSITIVE_INTS"
        ]:
            positive = ast.literal_eval(node.value)
        if isinstance(node, ast.ClassDef) and node.name == "PPOConfig":
            body = node.body
    fields: dict[str, ConfigField] = {}
    for i, node in enumerate(body):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        after = body[i + 1] if i + 1 < len(body) else None
        is_doc = (
            isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        )
        kind, element, optional = _kind(node.annotation)
        name = node.target.id
        fields[name] = ConfigField(
            name=name,
            kind=kind,
            default=ast.literal_eval(node.value),
            doc=_one_line(after.value.value) if is_doc else "",
            element=element,
            optional=optional,
            positive=name in positive,
            maximum=LIMITS.get(name, MAX_INT if "int" in (kind, element) else None),
            above_zero=name in ABOVE_ZERO,
        )
    return fields


# ------------------------------------------------------------------ the grammar
def parse_value(name: str, text: str, option: str = "--set") -> Any:
    """``text`` as a value of config field ``name``, or a one-line ``ValueError`` naming the
    option, the field, the value and the expected type."""
    field = config_field(name, option)
    try:
        return field.parse(text)
    except ValueError as err:
        raise ValueError(f"{option} {name}: {err}") from None


def config_field(name: str, option: str = "--set") -> ConfigField:
    """The field called ``name``, or a one-line ``ValueError`` listing the fields."""
    fields = config_fields()
    if name not in fields:
        raise ValueError(
            f"{option} {name!r}: unknown config field; {option} takes "
            f"{USAGE.get(option, 'FIELD=VALUE')} with a config field ({', '.join(fields)})"
        )
    return fields[name]


def split_assignment(item: str, option: str = "--set") -> tuple[str, str]:
    """``"gamma=0.99"`` -> ``("gamma", "0.99")``; ``ValueError`` without a ``=``."""
    name, sep, text = item.partition("=")
    if not sep or not name.strip():
        raise ValueError(
            f"{option} takes {USAGE.get(option, 'FIELD=VALUE')} with a config field, got {item!r}"
        )
    return name.strip(), text


def parse_overrides(
    items: list[str] | None, option: str = "--set", flags: dict[str, str] | None = None
) -> dict[str, Any]:
    """``["gamma=0.99", "mlp_features=[64,64]"]`` -> ``{"gamma": 0.99, "mlp_features":
    (64, 64)}`` (the last of a repeated field wins). ``flags`` maps the fields that the command
    sets with their own flag to that flag: ``--set`` refuses them."""
    overrides: dict[str, Any] = {}
    for item in items or []:
        name, text = split_assignment(item, option)
        config_field(name, option)
        if flags and name in flags:
            raise ValueError(f"{option} {name}: give it with {flags[name]}")
        overrides[name] = parse_value(name, text, option)
    return overrides


def split_values(text: str) -> list[str]:
    """``"1e-3,3e-4"`` -> ``["1e-3", "3e-4"]``; commas inside brackets belong to the value:
    ``"[64,64],[32]"`` -> ``["[64,64]", "[32]"]``."""
    values, depth, start = [], 0, 0
    for i, char in enumerate(text):
        depth += {"[": 1, "(": 1, "]": -1, ")": -1}.get(char, 0)
        if char == "," and depth == 0:
            values.append(text[start:i])
            start = i + 1
    values.append(text[start:])
    return values


# --------------------------------------------------------------------- argparse
def add_config_option(
    parser: argparse.ArgumentParser,
    name: str,
    *flags: str,
    default: Any = None,
    note: str | None = None,
    raw: bool = False,
    metavar: str | None = None,
) -> None:
    """A flag that sets config field ``name``: its type, default and help come from the field
    (``default`` overrides the dataclass's for one command, ``note`` adds to the help). With
    ``raw`` the text is kept for the command to parse (``--preference`` needs the run's
    number of objectives). ``parser`` may be an argument group."""
    field = config_fields()[name]

    def parse(text: str) -> Any:
        try:
            return field.parse(text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    parser.add_argument(
        *(flags or ("--" + name.replace("_", "-"),)),
        dest=name,
        type=str if raw else parse,
        default=field.default if default is None else default,
        metavar=metavar or ("TEXT" if raw else field.metavar),
        help=field.help(default, note),
    )


def fields_epilog(exclude: set[str] | frozenset[str] = frozenset(), title: str = "") -> str:
    """The config fields not in ``exclude``, one per line with type, default and docstring:
    the epilog of a command with ``--set`` (laid out by ``common.HelpFormatter``)."""
    lines = [title or "config fields for --set FIELD=VALUE (repeatable):"]
    for field in config_fields().values():
        if field.name not in exclude:
            default = field.format(field.default)
            lines.append(f"  {field.name}={field.metavar} (default {default}): {field.doc}")
    return "\n".join(lines)


__all__ = [
    "ConfigField",
    "add_config_option",
    "config_field",
    "config_fields",
    "fields_epilog",
    "parse_overrides",
    "parse_value",
    "split_assignment",
    "split_values",
]
