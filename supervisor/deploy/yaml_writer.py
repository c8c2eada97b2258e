"""The deploy files' YAML, written by pyyaml: block style in the order the documents are built, a
file's text (the scenario in a ConfigMap) as a literal block, and the compose command lines on one
line, where they read best."""

from __future__ import annotations

import yaml

FLOW_KEYS = ("command", "entrypoint")


class _Flow(list):
    """A list written on one line."""


class _Dumper(yaml.SafeDumper):
    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        # sequences indented under their key, as kubectl and compose files are usually written
        return super().increase_indent(flow, False)


def _text(dumper: yaml.SafeDumper, s: str) -> yaml.ScalarNode:
    return dumper.represent_scalar("tag:yaml.org,2002:str", s, style="|" if "\n" in s else None)


def _flow(dumper: yaml.SafeDumper, v: _Flow) -> yaml.SequenceNode:
    return dumper.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True)


_Dumper.add_representer(str, _text)
_Dumper.add_representer(_Flow, _flow)


def _mark(node, flow: tuple[str, ...]):
    if isinstance(node, dict):
        return {k: _Flow(v) if k in flow and isinstance(v, list) else _mark(v, flow)
                for k, v in node.items()}
    if isinstance(node, list):
        return [_mark(v, flow) for v in node]
    return node


def to_yaml(node, flow: tuple[str, ...] = ()) -> str:
    """Block-style YAML; lists under the keys in ``flow`` on one line."""
    return yaml.dump(_mark(node, flow), Dumper=_Dumper, sort_keys=False,
                     default_flow_style=False, width=10_000, allow_unicode=True)
