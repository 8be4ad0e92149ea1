"""Reading a configuration file, one way for every command that takes one.

The format follows the suffix: ``.toml`` is TOML, ``.json`` JSON, anything else YAML (``.yaml``,
``.yml``; JSON is a subset of it too). :func:`read_config_file` returns the parsed document and raises
:class:`ConfigFileError` with one line that starts with the path: what is wrong and, for YAML and
JSON, where (PyYAML's own message spans several lines).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["ConfigFileError", "read_config_file", "yaml_problem"]


class ConfigFileError(ValueError):
    """A configuration file that cannot be read or parsed (the message starts with its path)."""


def yaml_problem(exc: Exception) -> str:
    """A YAML error on one line: what is wrong and where."""
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return f"{problem}{where}"


def read_config_file(path: str | Path) -> Any:
    """The document in ``path`` (an empty YAML file is ``{}``). ``ConfigFileError`` when the file is
    missing, unreadable or not valid in the format its suffix names."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigFileError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigFileError(f"{path}: cannot read it: {exc}") from None
    # a byte-order mark (some editors write one): TOML read it as "Invalid statement (at line 1,
    # column 1)"; YAML skipped it and JSON named it
    text = text.removeprefix("\ufeff")
    suffix = path.suffix.lower()
    if suffix == ".toml":
        import tomllib

        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigFileError(f"{path}: not valid TOML: {exc}") from None
    if suffix == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigFileError(f"{path}: not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})") \
                from None
    import yaml

    try:
        data = yaml.load(text, Loader=_unique_key_loader())  # noqa: S506  (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        raise ConfigFileError(f"{path}: not valid YAML: {yaml_problem(exc)}") from None
    return {} if data is None else data


def _unique_key_loader() -> Any:
    """PyYAML's SafeLoader refusing a key given twice in one mapping: ``epochs: 2`` then ``epochs: 1``
    was read as 1 silently (the last one won; session 32)."""
    import yaml

    class UniqueKeyLoader(yaml.SafeLoader):
        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                try:
                    duplicate = key in seen
                except TypeError:  # an unhashable key: SafeLoader's own error follows
                    break
                if duplicate:
                    mark = key_node.start_mark
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r}", mark)
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

    return UniqueKeyLoader
