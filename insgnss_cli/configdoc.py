"""docs/config.md, generated from the config's JSON Schema: ``python -m insgnss_cli.configdoc > docs/config.md``
(or ``insgnss process --print-config-doc``). ``tests/test_configdoc.py`` fails when the committed
file differs from what this prints, so edit the ``Field(description=...)`` texts in config.py and
regenerate instead of editing the Markdown.
"""

from __future__ import annotations

import json
from typing import Any

HEADER = """# Configuration reference

`insgnss process CONFIG.yaml` reads a YAML mapping with the keys below; every section is
optional except `trial`, unknown keys are refused, relative paths in the file resolve against the
config file's folder, and `--set key.path=value` overrides any key (value parsed as YAML; a relative
path given with `--set` resolves against the current directory, where it was typed).
Generated from the JSON Schema (`insgnss process --print-schema`) by
`python -m insgnss_cli.configdoc > docs/config.md`; do not edit by hand.

Conventions: SI inside, human units in the keys' names (`_deg`, `_deg_h`, `_mg`, `_ppm`, `_s`,
`_m`); body frame x right, y forward, z up; local level ENU; attitude roll, pitch, heading with
heading clockwise from north; times in seconds after the trial's first IMU sample unless the key
says otherwise.
"""


def _ref_name(ref: str) -> str:
    return ref.rsplit("/", 1)[-1]


def _type(node: dict) -> str:
    """A short human type of a schema node."""
    if "$ref" in node:
        return f"mapping ({_ref_name(node['$ref'])})"
    if "enum" in node:
        return " | ".join(json.dumps(v) for v in node["enum"])
    if "const" in node:
        return json.dumps(node["const"])
    if "anyOf" in node:
        return " | ".join(_type(n) for n in node["anyOf"])
    t = node.get("type")
    if t == "array":
        if "prefixItems" in node:
            return "[" + ", ".join(_type(n) for n in node["prefixItems"]) + "]"
        return f"list of {_type(node.get('items', {}))}"
    if t == "object":
        extra = node.get("additionalProperties")
        return f"mapping of {_type(extra)}" if isinstance(extra, dict) else "mapping"
    return {"number": "number", "integer": "integer", "string": "string", "boolean": "boolean",
            "null": "null"}.get(t, str(t) if t else "any")


def _bounds(node: dict) -> str:
    parts = []
    for key, sym in (("exclusiveMinimum", ">"), ("minimum", "≥"), ("exclusiveMaximum", "<"), ("maximum", "≤")):
        for n in [node, *node.get("anyOf", [])]:
            if key in n:
                parts.append(f"{sym} {n[key]:g}")
    return ", ".join(parts)


def _default(node: dict, required: bool) -> str:
    if "default" in node:
        return f"`{json.dumps(node['default'], ensure_ascii=False)}`"
    if required:
        return "required"
    return "its section's defaults" if _refs(node) and not _type(node).startswith("list") else "empty"


def _refs(node: dict) -> list[str]:
    if "$ref" in node:
        return [_ref_name(node["$ref"])]
    out = []
    for n in node.get("anyOf", []) + ([node["items"]] if isinstance(node.get("items"), dict) else []):
        out += _refs(n)
    return out


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def config_markdown() -> str:
    """docs/config.md: one section per config model in the order they are reached from the top."""
    from insgnss_cli.config import Config

    schema = Config.model_json_schema()
    defs: dict[str, Any] = schema.get("$defs", {})
    sections: list[tuple[str, str, dict]] = [("(top level)", "Config", schema)]
    reached: dict[str, list[str]] = {"Config": ["(top level)"]}  # every key whose value a model is
    i = 0
    while i < len(sections):  # breadth first: a model's section where it is first reached
        path, _, model = sections[i]
        i += 1
        for key, node in model.get("properties", {}).items():
            full = key if path == "(top level)" else f"{path}.{key}"
            for ref in _refs(node):
                if ref in defs and ref not in reached:
                    sections.append((full, ref, defs[ref]))
                reached.setdefault(ref, [])
                if full not in reached[ref]:
                    reached[ref].append(full)
    lines = [HEADER]
    for path, name, model in sections:
        keys = reached[name]
        title = "Top level" if path == "(top level)" else ", ".join(f"`{k}`" for k in keys)
        shared = f" ({name}: the same keys under each, written … below)" if len(keys) > 1 else ""
        lines += ["", f"## {title}{shared}", ""]
        if model.get("description"):
            lines += [_cell(model["description"]), ""]
        lines += ["| key | type | default | description |", "|---|---|---|---|"]
        for key, node in model.get("properties", {}).items():
            full = key if path == "(top level)" else f"{path if len(keys) == 1 else '…'}.{key}"
            bounds = _bounds(node)
            typ = _type(node) + (f" ({bounds})" if bounds else "")
            default = _default(node, key in model.get("required", []))
            lines.append(f"| `{full}` | {_cell(typ)} | {_cell(default)} | {_cell(node.get('description', ''))} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    sys.stdout.write(config_markdown())
