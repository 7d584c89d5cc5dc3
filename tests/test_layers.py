"""The package's layering (docs/design.md): every import inside ``jaxfc`` goes to its own
layer or a layer below it, no private name crosses modules, no package attribute hides a
module, and every public name of a layer is documented."""

from __future__ import annotations

import ast
import importlib
import pkgutil
import sys
import types
from pathlib import Path

import pytest

import jaxfc

PACKAGE = Path(jaxfc.__file__).parent
LAYERS = (
    "sim",
    "components",
    "vehicles",
    "adaptation",
    "plants",
    "controllers",
    "analysis",
    "loops",
    "config",
    "studies",
    "tuning",
    "app",
)


def _imports():
    """``(file, line, importing module parts, imported module parts, names)`` of every
    relative import in the package, at any depth (function-level imports included)."""
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = ("jaxfc", *path.relative_to(PACKAGE).with_suffix("").parts)
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = list(parts[:-1])
                if node.level > 1:
                    base = base[: len(base) - node.level + 1]
                target = (*base, *(node.module.split(".") if node.module else ()))
                yield path, node.lineno, parts, target, [a.name for a in node.names]


def test_the_layers_are_the_subpackages():
    folders = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert folders == set(LAYERS)


def test_every_import_goes_down_or_stays_in_its_layer():
    upward = []
    for path, line, parts, target, _ in _imports():
        if len(parts) < 3 or len(target) < 2 or target[1] not in LAYERS:
            continue
        if LAYERS.index(target[1]) > LAYERS.index(parts[1]):
            upward.append(f"{path.relative_to(PACKAGE)}:{line}: {parts[1]} -> {target[1]}")
    assert not upward, "imports against the layering:\n" + "\n".join(upward)


def test_no_private_name_crosses_modules():
    crossing = [
        f"{path.relative_to(PACKAGE)}:{line}: {'.'.join(target)}.{name}"
        for path, line, parts, target, names in _imports()
        for name in names
        if name.startswith("_")
        and not name.startswith("__")
        and target != parts
        # a private module imported as a whole is a module of the layer, not a name
        and not (PACKAGE.joinpath(*target[1:], f"{name}.py")).is_file()
    ]
    assert not crossing, "private names imported from another module:\n" + "\n".join(crossing)


def test_modules_of_a_layer_are_private_and_no_attribute_hides_one():
    for layer in LAYERS:
        folder = PACKAGE / layer
        modules = [p.stem for p in folder.glob("*.py") if p.stem != "__init__"]
        assert all(m.startswith("_") for m in modules), (layer, modules)
        package = importlib.import_module(f"jaxfc.{layer}")
        for m in modules:
            attr = getattr(package, m, None)
            assert attr is None or isinstance(attr, types.ModuleType), (layer, m)
    # the engine's module is not the function of the same name
    assert callable(jaxfc.simulate) and jaxfc.sim.simulate is jaxfc.simulate
    from jaxfc.sim import FixedStepRK, RunningPeaks  # noqa: F401


@pytest.mark.parametrize("layer", LAYERS)
def test_a_layer_re_exports_what_its_modules_define(layer):
    """Every public class and function defined in a layer's modules is a name of the layer
    (so a user never imports from a private module)."""
    package = importlib.import_module(f"jaxfc.{layer}")
    missing = []
    for info in pkgutil.iter_modules(package.__path__):
        module = importlib.import_module(f"jaxfc.{layer}.{info.name}")
        for name, obj in vars(module).items():
            if name.startswith("_") or not isinstance(obj, type | types.FunctionType):
                continue
            if getattr(obj, "__module__", None) == module.__name__ and not hasattr(package, name):
                missing.append(f"{module.__name__}.{name}")
    assert not missing, f"defined but not re-exported by jaxfc.{layer}: {missing}"


def test_every_public_name_of_a_layer_is_in_the_api_reference():
    sys.path.insert(0, str(PACKAGE.parent / "docs" / "hooks"))
    try:
        import jaxfc_docs
    finally:
        sys.path.pop(0)
    pages = (PACKAGE.parent / "docs" / "api").glob("*.md")
    documented = {
        line.split(": ", 1)[1].split()[0]
        for page in pages
        for line in page.read_text(encoding="utf-8").splitlines()
        if line.startswith("<!-- api-layer: ")
    }
    assert documented == {f"jaxfc.{layer}" for layer in LAYERS if layer != "app"}
    for layer in sorted(documented):
        package = importlib.import_module(layer)
        public = {
            n
            for n, v in vars(package).items()
            if not n.startswith("_") and not isinstance(v, types.ModuleType)
        }
        listed = {n for names in jaxfc_docs.layer_modules(layer).values() for n in names}
        assert public == listed, (layer, sorted(public ^ listed))
