"""What the commands share: the run options (torch threads, ``--device``, the progress bar,
the allocator tuning), the set-up they ask for, and override flags derived from a config
dataclass: every field ``T | None = None``, with the field's comment as its help, so that a
field the user leaves out keeps the preset's or the init checkpoint's value."""

from __future__ import annotations

import ast
import inspect
import io
import textwrap
import tokenize
import typing
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields, make_dataclass
from typing import Annotated, Any

import torch
import tyro

from agents.device import resolve


@dataclass(kw_only=True)
class Threads:
    threads: int | None = None
    """torch threads (default: all cores)"""


@dataclass(kw_only=True)
class OnDevice(Threads):
    device: str = "auto"
    """auto (a CUDA GPU if torch sees one, else the CPU), cpu, cuda or cuda:N"""


@dataclass(kw_only=True)
class Progress:
    no_progress: bool = False
    """hide the progress bar"""


@dataclass(kw_only=True)
class Training:
    no_malloc_tuning: bool = False
    """do not re-execute with glibc's malloc tuned (MALLOC_* variables)"""


def prepare(args: Any, command: str) -> torch.device | None:
    """Set torch's threads (``--threads``) and resolve ``--device`` where the command has one
    (None where it has not); a bad device exits with the command's name."""
    if getattr(args, "threads", None):
        torch.set_num_threads(args.threads)
    if not isinstance(args, OnDevice):
        return None
    try:
        return resolve(args.device)
    except ValueError as exc:
        raise SystemExit(f"{command}: {exc}") from None


def check_lists(args: Any, command: str) -> None:
    """Exit as argparse does for ``nargs="+"`` where a list argument without a default (one
    that must be given) was given no value."""
    hints = typing.get_type_hints(type(args), include_extras=True)
    for f in fields(args):
        value = getattr(args, f.name)
        if (f.default is MISSING and f.default_factory is MISSING and isinstance(value, list)
                and not value):
            positional = "Positional" in repr(hints[f.name])
            name = f.name.upper() if positional else "--" + f.name.replace("_", "-")
            raise SystemExit(f"{command}: {name} needs at least one value")


def field_docs(cls: type) -> dict[str, str]:
    """Each field's help from the dataclass source: the comment lines right above it, the
    comment after it and its docstring (a string after it); '# -- section' lines are
    headings, not help."""
    source = textwrap.dedent(inspect.getsource(cls))
    comments, code = {}, set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = (tok.string.lstrip("#").strip(), tok.start[0] in code)
        elif tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT):
            code.add(tok.start[0])
    body = ast.parse(source).body[0].body
    docs = {}
    for node, after in zip(body, [*body[1:], None]):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        above, k = [], node.lineno - 1
        while k in comments and not comments[k][1] and not comments[k][0].startswith("--"):
            above.insert(0, comments[k][0])
            k -= 1
        end = comments.get(node.end_lineno, ("", False))
        inline = [end[0]] if end[1] else []
        string = ([" ".join(after.value.value.split())]
                  if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                  and isinstance(after.value.value, str) else [])
        docs[node.target.id] = " ".join(above + inline + string)
    return docs


def overrides_of(cls: type, exclude: tuple[str, ...] = (),
                 default: Callable[[str], str] = lambda name: "keep") -> type:
    """A dataclass of overrides of ``cls``'s fields (less ``exclude``): each ``T | None``,
    None where the user gave no flag, with the field's help and ``default(name)`` as the
    default shown in the help."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    spec = []
    for f in fields(cls):
        if f.name in exclude:
            continue
        arg = tyro.conf.arg(help=docs.get(f.name) or f.name.replace("_", " "),
                            help_behavior_hint=f"(default: {default(f.name)})")
        spec.append((f.name, Annotated[hints[f.name] | None, arg],
                     field(default=None)))
    out = make_dataclass(f"{cls.__name__}Overrides", spec, kw_only=True)
    out.__doc__ = f"{cls.__name__} fields to change (a field left out keeps its value)"
    return out


def given(overrides: Any) -> dict[str, Any]:
    """The fields of an overrides dataclass that the user gave."""
    return {f.name: getattr(overrides, f.name) for f in fields(overrides)
            if getattr(overrides, f.name) is not None}
