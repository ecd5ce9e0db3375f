"""``manami dataflow``: the service table's dataflow (protocol/services.py) as a page, with a Mermaid graph.

docs/dataflow.md is this command's output (tests/protocol/test_dataflow.py checks it is up to date):
``manami dataflow > docs/dataflow.md`` after a change of the table. ``--mermaid`` prints the graph alone.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable

from protocol.services import BUS, SERVICES, TOOLS, Flow, ServiceSpec, matches

REGENERATE = "manami dataflow > docs/dataflow.md"


def _id(spec: ServiceSpec) -> str:
    return f"s_{spec.name}"


def _message(flow: Flow) -> str:
    return flow.message.__name__ if flow.message is not None else ""


def _names(specs: Iterable[ServiceSpec]) -> str:
    return ", ".join(s.name for s in specs) or "-"


def _concrete(flows: Iterable[Flow]) -> list[Flow]:
    return [f for f in flows if not f.wildcard]


def published_keys(bus: tuple[ServiceSpec, ...]) -> list[str]:
    """Every key some process puts on by name, in table order."""
    return list(dict.fromkeys(f.key for spec in bus for f in _concrete(spec.publishes)))


def mermaid(bus: tuple[ServiceSpec, ...] = BUS) -> str:
    """A Mermaid flowchart: an arrow from each publisher to each subscriber of a key, labelled with the
    keys; dashed: only with the browser body; dotted, to the one asked: gets."""
    lines = ["flowchart LR"]
    for spec in bus:
        if any(True for _ in spec.flows()):
            shape = ("([", "])") if spec.kind == "tool" else ("[", "]")
            lines.append(f'  {_id(spec)}{shape[0]}"{spec.name}"{shape[1]}')
    edges: dict[tuple[str, str, str], list[str]] = {}
    for publisher in bus:
        for flow in _concrete(publisher.publishes):
            for listener in bus:
                heard = [f for f in listener.subscribes if f.key == flow.key]
                if heard and listener is not publisher:
                    arrow = "-.->" if flow.browser or all(f.browser for f in heard) else "-->"
                    edges.setdefault((_id(publisher), arrow, _id(listener)), []).append(flow.key)
    for asker in bus:
        for flow in _concrete(asker.asks):
            for answerer in bus:
                if any(f.key == flow.key for f in answerer.answers):
                    edges.setdefault((_id(asker), "-.->", _id(answerer)), []).append(f"get {flow.key}")
    for (source, arrow, target), labels in edges.items():
        lines.append(f'  {source} {arrow}|"{"<br>".join(labels)}"| {target}')
    return "\n".join(lines) + "\n"


def _table(header: tuple[str, ...], rows: Iterable[tuple[str, ...]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    return out


def _notes(put: list[tuple[ServiceSpec, Flow]], heard: list[tuple[ServiceSpec, Flow]]) -> str:
    """The publishers' notes, then each listener's, named."""
    notes = [f.note for _, f in put if f.note] + [f"{s.name}: {f.note}" for s, f in heard if f.note]
    return "; ".join(dict.fromkeys(notes))


def page(bus: tuple[ServiceSpec, ...] = BUS) -> str:
    """docs/dataflow.md: the graph, then every key put, every queryable, every token and the tools."""
    lines = [
        "# The dataflow",
        "",
        "<!-- generated from protocol/services.py by `manami dataflow`: do not edit; after a change of the",
        f"     table run `{REGENERATE}` (tests/protocol/test_dataflow.py checks it) -->",
        "",
        "Every process of a robot meets the others only on the bus. Each key below is relative to the",
        "robot's prefix `manami/<robot>/`; its first segment names the service that puts on it (the",
        "operator's controls are `control/`). The table these come from, `protocol/services.py`, also",
        "gives the launch order of `manami up`, the learner's subscriptions, the hostile fault scenario's",
        "targets and the fleet's access control.",
        "",
        "Solid arrows: the key is put and heard with any back-end; dashed: only with the browser body",
        "(`manami up --body browser`), or a get (`get KEY`) and its answer.",
        "",
        "```mermaid",
        mermaid(bus).rstrip("\n"),
        "```",
        "",
        "## Keys put",
        "",
    ]
    rows: list[tuple[str, ...]] = []
    for key in published_keys(bus):
        put = [(s, f) for s in bus for f in s.publishes if f.key == key]
        heard = [(s, f) for s in bus for f in s.subscribes if f.key == key]
        watching = [s for s in bus for f in s.subscribes if f.wildcard and matches(f.key, key)]
        browser = all(f.browser for _, f in put) or (bool(heard) and all(f.browser for _, f in heard))
        rows.append(
            (
                f"`{key}`",
                _message(put[0][1]),
                _names(s for s, _ in put),
                _names(s for s, _ in heard),
                _names(watching),
                "yes" if browser else "",
                _notes(put, heard),
            )
        )
    lines += _table(("key", "message", "put by", "heard by", "also seen by", "browser body only", "notes"), rows)
    lines += ["", "## Queryables (a get on the key is answered)", ""]
    rows = []
    for spec in bus:
        for flow in spec.answers:
            askers = [s for s in bus for f in s.asks if matches(f.key, flow.key)]
            rows.append((f"`{flow.key}`", _message(flow), spec.name, _names(askers), flow.note))
    lines += _table(("key", "answer", "answered by", "asked by", "notes"), rows)
    lines += ["", "## Liveliness tokens", ""]
    rows = []
    for spec in bus:
        for flow in _concrete(spec.tokens):
            watchers = [s for s in bus for f in s.watches if matches(f.key, flow.key)]
            rows.append((f"`{flow.key}`", spec.name, _names(watchers), "yes" if flow.browser else "", flow.note))
    lines += _table(("token", "held by", "watched by", "browser body only", "notes"), rows)
    lines += ["", "## The services, in launch order", ""]
    lines += _table(
        ("service", "identity", "what it does", "waits for its listeners"),
        ((s.name, s.identity or "-", s.summary, "yes" if s.awaits_listeners else "") for s in SERVICES),
    )
    lines += ["", "## The tools (`manami <name>`)", ""]
    lines += _table(
        ("tool", "what it does", "puts on", "hears", "asks"),
        (
            (
                t.name,
                t.summary,
                _keys(t.publishes),
                _keys(t.subscribes),
                _keys(t.asks),
            )
            for t in TOOLS
        ),
    )
    return "\n".join(lines) + "\n"


def _keys(flows: Iterable[Flow]) -> str:
    return ", ".join(f"`{f.key}`" + (f" ({f.note})" if f.note else "") for f in flows) or "-"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mermaid", action="store_true", help="print the Mermaid graph alone")


def run(args: argparse.Namespace) -> int:
    print(mermaid() if args.mermaid else page(), end="")
    return 0
