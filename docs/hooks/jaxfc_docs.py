"""mkdocs hooks for the jaxfc documentation (listed under ``hooks:`` in ``mkdocs.yml``).

* Figures: a page links ``figures/<path>.png``; the file served is
  ``experiments/results/<path>.png``, the committed output of the experiment that made it,
  so the documentation shows the committed results without copies of them in ``docs/``.
* Docstrings: Sphinx roles (``:class:`~jaxfc.x.Y```) are shown as code (``Y``); the
  API reference reads Google-style docstrings, in which such roles have no meaning.
* Configuration reference: a line ``<!-- config-reference: module:Model [table] -->`` is
  replaced by tables of every key of the pydantic model ``Model`` (and of its sub-tables),
  read from the model itself, so the reference cannot drift from the code; a line
  ``<!-- config-names: module:REGISTRY -->`` by a table of a registry's names (dispersed
  quantities, tunables, objective terms, metrics).
* API reference: a line ``<!-- api-layer: jaxfc.<layer> -->`` is replaced by the layer's
  reference: for each of its private modules, in the order the layer imports them, the
  module's docstring and every public object it defines, each under the public name the
  layer re-exports. A name added to a layer is therefore documented without editing a page.
"""

from __future__ import annotations

import importlib
import inspect
import re
import types
import typing
from pathlib import Path

import annotated_types
from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File
from pydantic import BaseModel
from pydantic_core import PydanticUndefined

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "experiments" / "results"
FIGURE = re.compile(r"\]\((figures/[^)\s]+)\)")
MARKER = re.compile(r"^<!-- config-reference: (\S+):(\w+)(?: (\S+))? -->$", re.M)
ROLE = re.compile(r":(?:class|func|meth|mod|data|attr|exc|obj):<code>(~?)([^<]+)</code>")
NAMES = re.compile(r"^<!-- config-names: (\S+):(\w+) -->$", re.M)
LAYER = re.compile(r"^<!-- api-layer: (\S+) -->$", re.M)


# --------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------


def on_files(files, config):
    docs = Path(config["docs_dir"])
    wanted = set()
    for page in docs.rglob("*.md"):
        wanted.update(FIGURE.findall(page.read_text(encoding="utf-8")))
    for uri in sorted(wanted):
        source = RESULTS / uri.removeprefix("figures/")
        if not source.is_file():
            raise PluginError(f"{uri}: no such file {source.relative_to(ROOT)}")
        files.append(File.generated(config, uri, abs_src_path=str(source)))
    return files


# --------------------------------------------------------------------------------------
# Docstrings
# --------------------------------------------------------------------------------------


def on_page_content(html, page, config, files):
    def code(m):
        target = m.group(2)
        return f"<code>{target.rsplit('.', 1)[-1] if m.group(1) else target}</code>"

    return ROLE.sub(code, html)


# --------------------------------------------------------------------------------------
# Configuration reference
# --------------------------------------------------------------------------------------


def on_page_markdown(markdown, page, config, files):
    markdown = LAYER.sub(lambda m: _layer(m.group(1)), markdown)
    markdown = MARKER.sub(lambda m: _reference(m.group(1), m.group(2), m.group(3)), markdown)
    return NAMES.sub(lambda m: _names(m.group(1), m.group(2)), markdown)


# --------------------------------------------------------------------------------------
# API reference of a layer
# --------------------------------------------------------------------------------------


def layer_modules(layer: str) -> dict[str, list[str]]:
    """``{private module: [public names it defines, in source order]}`` of a layer, the
    modules in the order the layer's ``__init__`` imports them."""
    package = importlib.import_module(layer)
    out: dict[str, list[str]] = {}
    for name in vars(package):
        obj = getattr(package, name)
        if name.startswith("_") or isinstance(obj, types.ModuleType):
            continue
        home = _home(layer, name)
        if home is not None:
            out.setdefault(home, []).append(name)
    for module, names in out.items():
        source = inspect.getsource(importlib.import_module(module))
        names.sort(key=lambda n: _position(source, n))
    return out


def _home(layer: str, name: str) -> str | None:
    """The private module of ``layer`` that defines ``name`` (by source text, so that
    constants are found as well as classes and functions)."""
    package = importlib.import_module(layer)
    for path in sorted(Path(package.__file__).parent.glob("_*.py")):
        if path.stem.startswith("__"):
            continue
        module = f"{layer}.{path.stem}"
        text = path.read_text(encoding="utf-8")
        if _position(text, name) < len(text):
            return module
    return None


def _position(source: str, name: str) -> int:
    m = re.search(rf"^(?:class |def |@\w+\s*\n(?:def |class ))?{re.escape(name)}\b[\s(:=\[]", source, re.M)
    m = m or re.search(rf"^(?:class|def) {re.escape(name)}\b", source, re.M)
    return m.start() if m else len(source)


def _layer(layer: str) -> str:
    modules = layer_modules(layer)
    if not modules:
        raise PluginError(f"api-layer: {layer} re-exports nothing")
    hidden = "    options:\n      members: false\n      show_root_heading: false\n"
    hidden += "      show_root_toc_entry: false\n"
    out = [f"::: {layer}\n{hidden}"]
    for module, names in modules.items():
        title = module.rsplit(".", 1)[-1].strip("_").replace("_", " ").capitalize()
        out.append(f"## {title}\n\n::: {module}\n{hidden}")
        out.extend(f"::: {layer}.{n}\n    options:\n      show_root_full_path: false\n" for n in names)
    return "\n".join(out)


def _import(module: str, name: str):
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as err:
        raise PluginError(f"config reference: cannot import {module}:{name}: {err}") from err


def _names(module: str, name: str) -> str:
    """A registry ``{name: entry}`` as a table: the entry's ``description``, ``unit`` and
    ``config_key`` where it has them, or the entry itself when it is a string (a unit)."""
    registry = _import(module, name)
    columns = [
        c
        for c in ("description", "unit", "config_key")
        if any(hasattr(v, c) for v in registry.values())
    ]
    if not columns:
        rows = [f"| `{k}` | {v} |" for k, v in registry.items()]
        return "\n".join(["| name | unit |", "|---|---|", *rows])
    head = "| name | " + " | ".join(c.replace("_", " ") for c in columns) + " |"
    rule = "|---|" + "---|" * len(columns)
    rows = []
    for k, v in registry.items():
        cells = [str(getattr(v, c, "")).replace("|", "\\|") for c in columns]
        cells = [f"`{x}`" if c == "config_key" else x for c, x in zip(columns, cells, strict=True)]
        rows.append(f"| `{k}` | " + " | ".join(cells) + " |")
    return "\n".join([head, rule, *rows])


def _reference(module: str, name: str, table: str | None) -> str:
    model = _import(module, name)
    out: list[str] = []
    _section(model, table, out, seen=set())
    return "\n".join(out)


def _is_model(tp) -> bool:
    return inspect.isclass(tp) and issubclass(tp, BaseModel)


def _strip(tp):
    """``(type, constraints)`` with ``Annotated`` unwrapped."""
    if typing.get_origin(tp) is typing.Annotated:
        base, *meta = typing.get_args(tp)
        inner, rules = _strip(base)
        for m in meta:
            rules += _rules(getattr(m, "metadata", [m]))
        return inner, rules
    return tp, []


def _rules(metadata) -> list[str]:
    out = []
    for m in metadata:
        for cls, sign, attr in (
            (annotated_types.Gt, ">", "gt"),
            (annotated_types.Ge, ">=", "ge"),
            (annotated_types.Lt, "<", "lt"),
            (annotated_types.Le, "<=", "le"),
        ):
            if isinstance(m, cls):
                out.append(f"{sign} {getattr(m, attr)}")
    return out


def _options(tp) -> list:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return list(typing.get_args(tp))
    return [tp]


def _type(tp) -> str:
    tp, rules = _strip(tp)
    origin = typing.get_origin(tp)
    suffix = f" {', '.join(rules)}" if rules else ""
    if origin is typing.Literal:
        return " \\| ".join(f'`"{v}"`' for v in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        parts = [_type(a) for a in typing.get_args(tp) if a is not type(None)]
        return " or ".join(dict.fromkeys(parts))
    if origin is list:
        return f"list of {_type(typing.get_args(tp)[0])}"
    if origin is dict:
        return f"table of {_type(typing.get_args(tp)[1])}"
    if _is_model(tp):
        return "table"
    names = {float: "number", int: "integer", str: "string", bool: "boolean"}
    return names.get(tp, getattr(tp, "__name__", str(tp))) + suffix


def _toml(value) -> str:
    if isinstance(value, BaseModel):  # the keys given, not the defaults they imply
        data = value.model_dump(mode="json", exclude_none=True, include=value.model_fields_set)
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in data.items()) + "}"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _default(field) -> str:
    if field.is_required():
        return "required"
    value = field.default
    if value is PydanticUndefined or value is None:
        return "not set"
    if isinstance(value, BaseModel) and not value.model_fields_set:
        return "the defaults below"
    if value == [] or value == {}:
        return "empty"
    return f"`{_toml(value)}`"


def _tag(model) -> tuple[str, str] | None:
    for key in ("kind", "dist"):
        f = model.model_fields.get(key)
        if f is not None and f.is_required() and typing.get_origin(f.annotation) is typing.Literal:
            return key, " | ".join(f'"{v}"' for v in typing.get_args(f.annotation))
    return None


def _doc(model) -> str:
    doc = model.__doc__ or ""
    if not doc or doc == BaseModel.__doc__ or doc.startswith("Usage docs:"):
        return ""
    doc = inspect.cleandoc(doc)
    doc = re.sub(r":(?:class|func|mod|data|attr):`~?([^`]+)`", r"`\1`", doc)
    return doc.replace("``", "`")


def _section(model, table: str | None, out: list[str], seen: set) -> None:
    """Tables for ``model`` at ``[table]`` (``None``: the file's top level), then its
    sub-tables, depth first."""
    if table is not None:
        tag = _tag(model)
        title = f"`[{table}]`" if not table.startswith("[") else f"`{table}`"
        if tag:
            title += f" with `{tag[0]} = {tag[1]}`"
        out += [f"### {title}", ""]
    doc = _doc(model) if table is not None else ""
    if doc and model not in seen:
        out += [doc, ""]
    nested: list[tuple[object, str]] = []
    rows = []
    for key, field in model.model_fields.items():
        annotation = field.annotation
        rules = _rules(field.metadata)
        kind = _type(annotation) + (f" {', '.join(rules)}" if rules else "")
        where = key if table is None else f"{table.strip('[]')}.{key}"
        for option in _options(_strip(annotation)[0]):
            option = _strip(option)[0]
            origin = typing.get_origin(option)
            if _is_model(option):
                nested.append((option, where))
            elif origin is dict:
                value = _strip(typing.get_args(option)[1])[0]
                for v in _options(value):
                    if _is_model(_strip(v)[0]):
                        nested.append((_strip(v)[0], f"{where}.NAME"))
            elif origin is list:
                item = _strip(typing.get_args(option)[0])[0]
                for v in _options(item):
                    if _is_model(_strip(v)[0]):
                        nested.append((_strip(v)[0], f"[[{where}]]"))
        rows.append(f"| `{key}` | {kind} | {_default(field)} |")
    if rows:
        out += ["| key | type | default |", "|---|---|---|", *rows, ""]
    seen.add(model)
    for sub, where in nested:
        _section(sub, where if where.startswith("[[") else where, out, seen)
