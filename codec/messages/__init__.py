"""The project's acoustic message set (TOML schemas shipped as package data)."""

from importlib import resources
from pathlib import Path

from ..bits import SchemaSet, load_schema


def message_files() -> list[Path]:
    return sorted(Path(str(p)) for p in resources.files(__package__).iterdir() if str(p).endswith(".toml"))


def load_project_messages() -> SchemaSet:
    return load_schema(*message_files())
