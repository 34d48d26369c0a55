"""The one YAML reader: profiles, campaigns, noise models, hardware files and mass calibrations are read here (ruamel's
round trip, so a profile copy keeps its comments), and turned into the plain data pydantic validates."""

from __future__ import annotations

from pathlib import Path

from ..errors import ProfileError


def read_yaml(path: Path):
    """Parse a YAML file with comments kept (ruamel round-trip), raising ProfileError with line and column."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import MarkedYAMLError, YAMLError

    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProfileError("file not found", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise ProfileError(f"cannot read: {e}", file=str(path)) from None
    yaml = YAML(typ="rt")
    try:
        return yaml.load(text)
    except MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "YAML"
        raise ProfileError(f"malformed YAML: {e.problem or e.context}", file=str(path), field=where) from None
    except YAMLError as e:
        raise ProfileError(f"malformed YAML: {e}", file=str(path)) from None


def plain(data):
    """ruamel's CommentedMap/Seq -> plain dict/list (pydantic wants mappings it knows)."""
    if isinstance(data, dict):
        return {str(k) if not isinstance(k, str) else k: plain(v) for k, v in data.items()}
    if isinstance(data, list):
        return [plain(v) for v in data]
    return data
