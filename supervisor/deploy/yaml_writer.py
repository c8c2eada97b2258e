"""A small YAML writer for the deploy files (block style; strings quoted unless plainly safe): the
files are simple, and a writer of our own keeps their layout stable for the diff in the tests."""

from __future__ import annotations

import json
import re

_PLAIN = re.compile(r"^[A-Za-z_/$][\w./${}()-]*$")
_KEYWORDS = {"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"}


def _scalar(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return json.dumps(v)
    s = str(v)
    return s if _PLAIN.match(s) and s.lower() not in _KEYWORDS else json.dumps(s)


FLOW_KEYS = ("command", "entrypoint")  # compose command lines read best on one line


def to_yaml(node, indent: int = 0, flow: tuple[str, ...] = ()) -> str:
    """Block-style YAML; lists of scalars under the keys in ``flow`` on one line."""
    pad = " " * indent
    if isinstance(node, dict):
        if not node:
            return pad + "{}\n"
        out = []
        for k, v in node.items():
            if isinstance(v, str) and "\n" in v:  # a file's text (the scenario in a ConfigMap)
                body = "".join(f"{pad}  {line}\n" if line else "\n" for line in v.rstrip("\n").split("\n"))
                out.append(f"{pad}{_scalar(k)}: |\n{body}")
            elif k in flow and isinstance(v, list) and all(not isinstance(c, dict | list) for c in v):
                out.append(f"{pad}{_scalar(k)}: [{', '.join(_scalar(c) for c in v)}]\n")
            elif isinstance(v, dict | list) and v:
                out.append(f"{pad}{_scalar(k)}:\n{to_yaml(v, indent + 2, flow)}")
            elif isinstance(v, list | dict):
                out.append(f"{pad}{_scalar(k)}: {'[]' if isinstance(v, list) else '{}'}\n")
            else:
                out.append(f"{pad}{_scalar(k)}: {_scalar(v)}\n")
        return "".join(out)
    if isinstance(node, list):
        out = []
        for v in node:
            text = to_yaml(v, indent + 2, flow) if isinstance(v, dict | list) and v else f"{pad}  {_scalar(v)}\n"
            out.append(f"{pad}- {text[indent + 2:]}")
        return "".join(out)
    return pad + _scalar(node) + "\n"
