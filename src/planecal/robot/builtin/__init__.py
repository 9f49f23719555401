"""Built-in robot models, shipped as YAML package data."""

from importlib import resources

import yaml

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when available (10x)


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in models, e.g. ``('puma560',)``."""
    files = resources.files(__name__).iterdir()
    return tuple(sorted(f.name[:-5] for f in files if f.name.endswith(".yaml")))


def builtin_text(name: str) -> str:
    """YAML text of a built-in model."""
    return resources.files(__name__).joinpath(f"{name}.yaml").read_text()


def builtin_doc(name: str) -> object:
    """The parsed YAML document of a built-in model (safe loading; libyaml's parser when
    installed: the same document as ``yaml.safe_load``, 10x faster)."""
    return yaml.load(builtin_text(name), Loader=_LOADER)  # a safe loader (SafeLoader's rules)
