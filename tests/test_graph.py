
import pytest

from autospec.specs import EVERYTHING, Box, SpecError
from autospec.specs.graph import AbstractGraph, Edge, Vertex, compile_graph
from autospec.specs.spec import alw, choose, ev, seq


def R(r: int, c: int):
    return Box([10 * r + 3, 10 * c + 3], [10 * r + 5, 10 * c + 5]).named(f"R{r}{c}")


def sixteen_rooms(i: int):
    s1 = choose(alw(ev(R(2, 0)), ~R(1, 0)), ev(R(0, 2)))
    s2 = seq(s1, ev(R(2, 2)))
    s3 = seq(s2, seq(choose(ev(R(2, 1)), ev(R(3, 2))), ev(R(3, 1))))
    s4 = seq(s3, seq(choose(ev(R(1, 1)), ev(R(3, 3))), alw(ev(R(1, 3)), ~R(2, 3))))
    s5 = seq(s4, seq(choose(ev(R(1, 1)), ev(R(0, 3))), ev(R(0, 1))))
    return [s1, s2, s3, s4, s5][i - 1]


@pytest.mark.parametrize("i,edges,vertices", [(1, 2, 3), (2, 4, 4), (3, 8, 7), (4, 12, 10),
                                              (5, 16, 13)])
def test_dirl_sixteen_rooms_sizes(i, edges, vertices):
    g = compile_graph(sixteen_rooms(i))
    assert (len(g.edges), len(g.vertices)) == (edges, vertices)
    assert all(e.source != e.target for e in g.edges)
    assert g.source == "start" and len(g.finals) >= 1


def test_achieve_and_ensuring_rules():
    A, C = R(0, 1), R(1, 1)
    g = compile_graph(ev(A))
    assert [v.name for v in g.vertices] == ["start", "R01"] and g.finals == ("R01",)
    assert g.edges == (Edge("start", "R01", EVERYTHING),)
    g = compile_graph(alw(ev(A), ~C))
    assert g.vertex("R01").region == A & ~C
    assert g.edges[0].safety == ~C
    assert g.vertex("start").region == EVERYTHING


def test_seq_glues_each_final_and_shares_second_part():
    g = compile_graph(seq(choose(ev(R(0, 1)), ev(R(1, 0))), ev(R(1, 1))))
    assert {e.key for e in g.edges} == {("start", "R01"), ("start", "R10"), ("R01", "R11"),
                                        ("R10", "R11")}
    assert g.finals == ("R11",)
    assert set(g.paths()) == {("start", "R01", "R11"), ("start", "R10", "R11")}


def test_repeated_labels_get_unique_names():
    g = compile_graph(seq(ev(R(0, 1)), ev(R(1, 1)), ev(R(0, 1))))
    assert [v.name for v in g.vertices] == ["start", "R01", "R11", "R01#2"]


def test_json_round_trip_and_mermaid():
    g = compile_graph(sixteen_rooms(4))
    back = AbstractGraph.from_json(g.to_json())
    assert back == g
    mm = g.to_mermaid({("start", "R20"): 0.5})
    assert mm.startswith("flowchart LR") and "p=0.50" in mm and "safe: !R10" in mm
    assert mm.count("-->") == len(g.edges)


def test_graph_validation_errors():
    v = (Vertex("start", EVERYTHING), Vertex("a", R(0, 1)))
    with pytest.raises(SpecError, match="self-loop"):
        AbstractGraph(v, (Edge("a", "a"),), "start", ("a",))
    with pytest.raises(SpecError, match="unknown vertex 'b'"):
        AbstractGraph(v, (Edge("start", "b"),), "start", ("a",))
    with pytest.raises(SpecError, match="cycle"):
        AbstractGraph(v, (Edge("start", "a"), Edge("a", "start")), "start", ("a",))
    with pytest.raises(SpecError, match="duplicate vertex"):
        AbstractGraph(v + (Vertex("a", EVERYTHING),), (), "start", ("a",))
    with pytest.raises(SpecError, match="missing key 'edges'"):
        AbstractGraph.from_dict({"vertices": [], "source": "s", "finals": []})
    with pytest.raises(SpecError, match="needs a Spec"):
        compile_graph("achieve A")  # type: ignore[arg-type]


def test_graph_updates_are_pure():
    g = compile_graph(ev(R(0, 1)))
    g2 = g.with_vertex_region("R01", R(0, 2)).with_vertex(Vertex("w", R(1, 1)))
    g2 = g2.with_edge(Edge("start", "w")).with_edge(Edge("w", "R01"))
    assert len(g.edges) == 1 and len(g2.edges) == 3 and g.vertex("R01").region == R(0, 1)
    assert g2.fresh_name("w") == "w#2"
    assert g2.without_edge(("start", "w")).edges[-1].key == ("w", "R01")


def test_state_dim_check_names_the_place():
    g = compile_graph(ev(Box([0, 0, 0], [1, 1, 1]).named("CUBE")))
    with pytest.raises(SpecError, match="vertex CUBE"):
        g.check_state_dim(2)


def test_draw_shows_every_vertex_and_edge_and_thickens_the_highlighted_path():
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch

    g = compile_graph(sixteen_rooms(3))
    path = next(iter(g.paths()))
    probs = {e.key: (0.95 if i % 2 else 0.0) for i, e in enumerate(g.edges)}
    fig = g.draw(probabilities=probs, highlight=path, title="16 rooms, spec 3")
    (ax,) = fig.axes
    assert ax.get_title() == "16 rooms, spec 3"
    arrows = [p for p in ax.patches if isinstance(p, FancyArrowPatch)]
    assert len(arrows) == len(g.edges)
    assert sum(a.get_linewidth() == 3.0 for a in arrows) == len(path) - 1
    # an edge known to fail is dashed red, a learned one solid green
    for e, a in zip(g.edges, arrows):
        assert (a.get_linestyle() == "--") == (probs[e.key] == 0.0)
    texts = [t.get_text() for t in ax.texts]
    assert sorted(t for t in texts if t in ("0.95", "0.00")) == \
        sorted(f"{p:.2f}" for p in probs.values())
    assert {v.name for v in g.vertices} <= set(texts)
    plt.close(fig)
