"""``autospec demo``: the embedded default scenario, end to end."""

from __future__ import annotations

from pathlib import Path

from autospec.envs.suites import load_suite
from autospec.specs.graph import compile_graph
from autospec.specs.text import to_text


def run_demo(out: Path) -> int:
    """Compile the default specification, print its abstract graph and save a drawing."""
    spec, _ = load_suite("9rooms", 5)
    graph = compile_graph(spec)
    out.mkdir(parents=True, exist_ok=True)
    print(f"specification: {to_text(spec)}")
    print(f"abstract graph: {len(graph.vertices)} vertices, {len(graph.edges)} edges, "
          f"finals {list(graph.finals)}")
    print(graph.to_mermaid())
    (out / "graph.json").write_text(graph.to_json())
    graph.draw(title=to_text(spec)).savefig(out / "graph.png", dpi=120)
    print(f"wrote {out / 'graph.json'} and {out / 'graph.png'}")
    return 0
