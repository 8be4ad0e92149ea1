"""One reader for every configuration file: the format follows the suffix, errors are one line
that starts with the path."""

from __future__ import annotations

from pathlib import Path

import pytest

from irpred.config_files import ConfigFileError, read_config_file


def test_each_suffix_reads_its_format(tmp_path: Path) -> None:
    for name, text in (("a.yaml", "w: 1\nlist: [1, 2]\n"), ("a.yml", "w: 1\nlist: [1, 2]\n"),
                       ("a.toml", "w = 1\nlist = [1, 2]\n"), ("a.json", '{"w": 1, "list": [1, 2]}'),
                       ("a.cfg", "{w: 1, list: [1, 2]}")):
        (tmp_path / name).write_text(text)
        assert read_config_file(tmp_path / name) == {"w": 1, "list": [1, 2]}, name
    (tmp_path / "empty.yaml").write_text("# nothing\n")
    assert read_config_file(tmp_path / "empty.yaml") == {}


@pytest.mark.parametrize(("name", "text", "says"), [
    ("bad.yaml", "w: [1,\nv: 2\n", r"bad\.yaml: not valid YAML: .*\(line \d+, column \d+\)$"),
    ("bad.toml", "w = \n", r"bad\.toml: not valid TOML: "),
    ("bad.json", '{"w": 1,\n}', r"bad\.json: not valid JSON: .* \(line 2, column 1\)$"),
    ("bin.yaml", None, r"bin\.yaml: cannot read it: "),
])
def test_bad_files_are_one_line_naming_the_file(tmp_path: Path, name: str, text: str | None, says: str) -> None:
    path = tmp_path / name
    if text is None:
        path.write_bytes(b"\xff\xfe\x00bad")
    else:
        path.write_text(text)
    with pytest.raises(ConfigFileError, match=says) as info:
        read_config_file(path)
    assert "\n" not in str(info.value)
    with pytest.raises(ConfigFileError, match=r"none\.yaml: no such file"):
        read_config_file(tmp_path / "none.yaml")


def test_a_yaml_key_given_twice_is_refused(tmp_path: Path) -> None:
    # Regression (session 32): the last of two equal keys won silently ("epochs: 2" then "epochs: 1")
    path = tmp_path / "dup.yaml"
    path.write_text("train:\n  epochs: 2\n  epochs: 1\n")
    with pytest.raises(ConfigFileError, match=r"dup.yaml: not valid YAML: duplicate key 'epochs' \(line 3"):
        read_config_file(path)
    path.write_text("a: &x {b: 1}\nc: *x\n")  # aliases and equal keys in different mappings stay fine
    assert read_config_file(path) == {"a": {"b": 1}, "c": {"b": 1}}


def test_a_byte_order_mark_is_read_past_in_every_format(tmp_path: Path) -> None:
    # Regression (session 32): TOML read the BOM as "Invalid statement (at line 1, column 1)"
    for name, text in (("a.toml", "epochs = 3\n"), ("a.yaml", "epochs: 3\n"), ("a.json", '{"epochs": 3}')):
        (tmp_path / name).write_text("\ufeff" + text, encoding="utf-8")
        assert read_config_file(tmp_path / name) == {"epochs": 3}, name
