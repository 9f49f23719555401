"""Built-in robot models, shipped as YAML package data."""

from importlib import resources


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in models, e.g. ``('puma560',)``."""
    files = resources.files(__name__).iterdir()
    return tuple(sorted(f.name[:-5] for f in files if f.name.endswith(".yaml")))


def builtin_text(name: str) -> str:
    """YAML text of a built-in model."""
    return resources.files(__name__).joinpath(f"{name}.yaml").read_text()
