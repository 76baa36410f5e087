"""TriCL (Step 2): losses against float64 references written from the equations, encoder and
batching, training behaviour, edge cases, checkpoint refusal, G_k refinement and its XML,
and the tricl-encode stage on a synthetic project."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from gala_core.data import schema
from gala_core.data.io import write_table
from gala_core.errors import ConfigError, GalaError
from gala_core.params import conf_section
from gala_core.tricl.knowledge import (
    Area,
    Membership,
    ObjectNode,
    RefineRule,
    SceneKnowledge,
    area_hits,
    memberships,
    refine,
    refine_all,
    refined_accuracy,
    rule_hits,
    select_rule,
    to_xml,
)
from gala_core.tricl.layers import HypergraphLayer, add_self_loops
from gala_core.tricl.losses import group_loss, membership_loss, node_loss, tricl_loss
from gala_core.tricl.models import TriCL
from gala_core.tricl.texts import (
    TextParams,
    encode_distinct,
    hyperedge_text,
    node_text,
    readable_attribute,
)
from gala_core.tricl.train import (
    TrainParams,
    collate,
    encode,
    load_checkpoint,
    loss_terms,
    make_graph,
    save_checkpoint,
    train,
    trained_params,
)
from gala_core.tricl.views import ViewParams, mask_features, mask_incidence
from tests.support.conf import knowledge_params, text_params

# conf/tricl at small sizes
SMALL = {**conf_section("tricl"), "hidden_dim": 16, "proj_dim": 16, "epochs": 3, "batch_size": 8,
         "lr": 0.005}


# ---------------------------------------------------------------- float64 references


def ref_cos(a, b):
    return float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))


def ref_infonce_sym(u, v, tau):
    """1/(2N) Σ_i [ℓ(u_i, v_i) + ℓ(v_i, u_i)], ℓ(a_i, b_i) = -log e^{s(a_i,b_i)/τ} /
    Σ_k e^{s(a_i,b_k)/τ}, one term at a time."""
    n = len(u)
    total = 0.0
    for a, b in ((u, v), (v, u)):
        for i in range(n):
            num = math.exp(ref_cos(a[i], b[i]) / tau)
            den = sum(math.exp(ref_cos(a[i], b[k]) / tau) for k in range(n))
            total += -math.log(num / den)
    return total / (2 * n)


def ref_D(z, y, W, b):
    return 1.0 / (1.0 + math.exp(-(float(z @ W @ y) + b)))


def ref_membership(z1, z2, y1, y2, W, b, H, tau):
    """1/(2|H|) Σ_{h_ij=1} [ℓ_m(z_i^1, y_j^2) + ℓ_m(z_i^2, y_j^1)], negatives {k: h_ik = 0}."""
    total, count = 0.0, 0
    for i in range(H.shape[0]):
        for j in range(H.shape[1]):
            if not H[i, j]:
                continue
            count += 1
            for z, y in ((z1, y2), (z2, y1)):
                pos = math.exp(ref_D(z[i], y[j], W, b) / tau)
                neg = sum(math.exp(ref_D(z[i], y[k], W, b) / tau)
                          for k in range(H.shape[1]) if not H[i, k])
                total += -math.log(pos / (pos + neg))
    return total / (2 * count)


def rel_err(a, b):
    return abs(a - b) / max(abs(b), 1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("tau", [0.07, 0.5])
def test_node_and_group_loss_match_reference(seed, tau):
    rng = np.random.default_rng(seed)
    u, v = rng.normal(size=(7, 5)), rng.normal(size=(7, 5))
    ref = ref_infonce_sym(u, v, tau)
    t = lambda a: torch.tensor(a, dtype=torch.float64)  # noqa: E731
    assert rel_err(float(node_loss(t(u), t(v), tau)), ref) < 1e-6
    assert rel_err(float(group_loss(t(u), t(v), tau)), ref) < 1e-6


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("tau", [0.07, 0.5])
def test_membership_loss_matches_reference(seed, tau):
    rng = np.random.default_rng(seed)
    n, m, d = 6, 4, 5
    H = rng.random((n, m)) < 0.4
    H[0] = True  # a node in every hyperedge: N_i^- empty, its terms are -log 1 = 0
    H[1, :] = False
    H[1, 2] = True
    z1, z2, y1, y2 = (rng.normal(size=(k, d)) for k in (n, n, m, m))
    model = TriCL(3, 4, d, 1).double()
    W = model.disc.weight[0].detach().numpy()
    b = float(model.disc.bias.detach())
    t = lambda a: torch.tensor(a, dtype=torch.float64)  # noqa: E731
    scores = model.membership_scores(t(z1), t(y2)).detach().numpy()
    for i in range(n):
        for j in range(m):
            assert rel_err(scores[i, j], ref_D(z1[i], y2[j], W, b)) < 1e-9
    index = torch.tensor(np.argwhere(H).T, dtype=torch.long)
    got = membership_loss(model.membership_scores(t(z1), t(y2)),
                          model.membership_scores(t(z2), t(y1)), index, tau)
    assert rel_err(float(got.detach()), ref_membership(z1, z2, y1, y2, W, b, H, tau)) < 1e-6


def test_total_loss_weights_and_switches():
    terms = {"n": torch.tensor(1.0), "g": torch.tensor(2.0), "m": torch.tensor(4.0)}
    assert float(tricl_loss(terms, ("n", "g", "m"), 0.5, 0.25)) == pytest.approx(3.0)
    assert float(tricl_loss(terms, ("g", "m"), 0.5, 0.25)) == pytest.approx(2.0)
    with pytest.raises(ConfigError, match="tricl.losses"):
        TrainParams.from_dict({**SMALL, "losses": ["n", "x"]})
    assert TrainParams.from_dict({**SMALL, "losses": ["m", "n"]}).losses == ("n", "m")


# ---------------------------------------------------------------- synthetic hypergraphs


def random_graph(rng: np.random.Generator, dim: int = 8, n: int | None = None,
                 m: int | None = None):
    n = int(rng.integers(1, 9)) if n is None else n
    m = int(rng.integers(0, 4)) if m is None else m
    pairs = [(i, int(rng.integers(0, m))) for i in range(n)] if m else []
    index = torch.tensor(pairs, dtype=torch.long).reshape(-1, 2).T.contiguous()
    return make_graph(torch.tensor(rng.normal(size=(n, dim)), dtype=torch.float32),
                      torch.tensor(rng.normal(size=(m, dim)), dtype=torch.float32), index)


def clustered_graphs(count: int, dim: int = 8, seed: int = 0):
    """Graphs whose hyperedges group nodes of one latent class (features = class + noise):
    there is structure for every loss term to learn."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(4, dim)) * 2
    graphs = []
    for _ in range(count):
        m = int(rng.integers(1, 4))
        classes = rng.integers(0, 4, size=m)
        edge_of = [j for j in range(m) for _ in range(int(rng.integers(1, 5)))]
        x = np.stack([centres[classes[j]] + rng.normal(size=dim) * 0.5 for j in edge_of])
        e = centres[classes] + rng.normal(size=(m, dim)) * 0.5
        index = torch.tensor([list(range(len(edge_of))), edge_of], dtype=torch.long)
        graphs.append(make_graph(torch.tensor(x, dtype=torch.float32),
                                 torch.tensor(e, dtype=torch.float32), index))
    return graphs


def test_self_loops_append_one_hyperedge_per_node():
    index = torch.tensor([[0, 1], [0, 0]])
    looped, total = add_self_loops(index, num_nodes=3, num_edges=1)
    assert total == 4
    assert looped.tolist() == [[0, 1, 0, 1, 2], [0, 0, 1, 2, 3]]


def test_views_mask_columns_and_incidences():
    g = torch.Generator().manual_seed(0)
    x = torch.ones(5, 200)
    masked = mask_features(x, 0.3, g)
    dropped = (masked == 0).all(dim=0)
    assert ((masked == 0).any(dim=0) == dropped).all()  # whole columns, same for every row
    assert 30 < int(dropped.sum()) < 90
    index = torch.stack([torch.arange(1000), torch.zeros(1000, dtype=torch.long)])
    assert 700 < mask_incidence(index, 0.2, g).size(1) < 900
    assert torch.equal(mask_features(x, 0.0, g), x)
    with pytest.raises(ConfigError, match="incidence_mask"):
        ViewParams.from_dict({**conf_section("tricl.views"), "incidence_mask": 1.0})


def test_batched_encoding_equals_each_graph_alone():
    """The block-diagonal batch does not leak between graphs."""
    rng = np.random.default_rng(3)
    graphs = [random_graph(rng) for _ in range(12)]
    p = TrainParams.from_dict(SMALL)
    model = TriCL(8, p.hidden_dim, p.proj_dim, p.layers)
    together = encode(model, graphs, batch_size=64)
    for k, g in enumerate(graphs):
        alone = encode(model, [g], batch_size=1)
        assert torch.allclose(together.nodes[k], alone.nodes[0], atol=1e-5)
        assert torch.allclose(together.hyperedges[k], alone.hyperedges[0], atol=1e-5)
        assert torch.allclose(together.membership[k], alone.membership[0], atol=1e-5)
        assert together.membership[k].shape == (g.x.size(0), g.e_attr.size(0))


def test_lone_node_keeps_its_signal():
    model = TriCL(8, 16, 16, 2)
    a = make_graph(torch.ones(1, 8), torch.zeros(0, 8), torch.zeros(2, 0, dtype=torch.long))
    b = make_graph(-torch.ones(1, 8), torch.zeros(0, 8), torch.zeros(2, 0, dtype=torch.long))
    out = encode(model, [a, b])
    assert not torch.allclose(out.nodes[0], out.nodes[1])


def test_node_skip_adds_the_root_term_to_the_node_output_only():
    """X^(l) with node_skip = the plain layer's X^(l) + X^(l-1) Θ_s; E^(l) is unchanged."""
    torch.manual_seed(0)
    skip = HypergraphLayer(6, 6, 5, 4, node_skip=True)
    plain = HypergraphLayer(6, 6, 5, 4)
    plain.load_state_dict({k: v for k, v in skip.state_dict().items()
                           if not k.startswith("node_self")})
    x, e = torch.randn(4, 6), torch.randn(3, 6)
    index, _ = add_self_loops(torch.tensor([[0, 1, 2, 3], [0, 0, 1, 1]]), 4, 1)
    e = torch.cat([e[:1], torch.zeros(4, 6)])
    x_skip, e_skip = skip(x, e, index)
    x_plain, e_plain = plain(x, e, index)
    assert torch.allclose(e_skip, e_plain)
    assert torch.allclose(x_skip - x_plain, x @ skip.node_self.weight.T, atol=1e-6)
    assert float((x_skip - x_plain).detach().abs().max()) > 1e-3
    assert plain.node_self is None


def test_gradients_are_finite():
    rng = np.random.default_rng(0)
    batch = collate([random_graph(rng) for _ in range(10)])
    p = TrainParams.from_dict(SMALL)
    model = TriCL(8, p.hidden_dim, p.proj_dim, p.layers)
    terms = loss_terms(model, batch, p, torch.Generator().manual_seed(0))
    tricl_loss(terms, p.losses, p.alpha_g, p.alpha_m).backward()
    grads = [q.grad for q in model.parameters() if q.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert any(float(g.abs().sum()) > 0 for g in grads)


def test_every_loss_term_falls_over_training():
    graphs = clustered_graphs(48)
    p = TrainParams.from_dict({**SMALL, "epochs": 40, "batch_size": 16, "hidden_dim": 32,
                               "proj_dim": 32, "tau_n": 0.5, "tau_g": 0.5, "tau_m": 0.5})
    _, history = train(graphs, 8, p, progress=False)
    for term in ("n", "g", "m", "loss"):
        first = np.mean([h[term] for h in history[:3]])
        last = np.mean([h[term] for h in history[-3:]])
        assert last < first * 0.97, f"L_{term}: {first:.4f} -> {last:.4f}"


def test_ablation_trains_only_its_terms():
    p = TrainParams.from_dict({**SMALL, "losses": ["g", "m"]})
    _, history = train(clustered_graphs(8), 8, p, progress=False)
    assert set(history[0]) == {"g", "m", "loss"}


def test_the_untrained_control_keeps_its_initialisation_and_logs_its_initial_loss():
    """tricl.untrained: the weights are build_model's seeded ones, and the history (what
    dvclive's plots and metrics/tricl.json show) is one entry, the loss at initialisation."""
    from gala_core.tricl.train import build_model

    graphs = clustered_graphs(8)
    p = TrainParams.from_dict({**SMALL, "untrained": True})
    logged = []
    model, history = train(graphs, 8, p, log_epoch=lambda e, m: logged.append((e, m)),
                           progress=False)
    init = build_model(8, p)
    for (k, va), vb in zip(model.state_dict().items(), init.state_dict().values()):
        assert torch.equal(va, vb), k
    assert len(history) == 1 and logged == [(0, history[0])]
    assert set(history[0]) == {"n", "g", "m", "loss"} and history[0]["loss"] > 0
    trained = train(graphs, 8, TrainParams.from_dict(SMALL), progress=False)[1]
    assert trained[-1]["loss"] < history[0]["loss"]  # training lowers what the control starts at


@pytest.mark.parametrize("case", ["one_node", "no_hyperedges", "empty_text", "empty_hyperedge"])
def test_degenerate_graphs_train_and_encode_without_nan(case):
    rng = np.random.default_rng(0)
    if case == "one_node":
        g = random_graph(rng, n=1, m=1)
    elif case == "no_hyperedges":
        g = random_graph(rng, n=4, m=0)
    elif case == "empty_text":  # E_θ of an empty text may be all zeros
        g = make_graph(torch.zeros(3, 8), torch.zeros(1, 8), torch.tensor([[0, 1, 2], [0, 0, 0]]))
    else:  # a hyperedge with no member at all
        g = make_graph(torch.randn(2, 8), torch.randn(2, 8), torch.tensor([[0, 1], [0, 0]]))
    p = TrainParams.from_dict({**SMALL, "epochs": 4})
    model, history = train([g], 8, p, progress=False)
    assert all(math.isfinite(v) for h in history for v in h.values())
    out = encode(model, [g])
    for t in (out.nodes[0], out.hyperedges[0], out.membership[0]):
        assert torch.isfinite(t).all()


def test_training_is_deterministic():
    graphs = clustered_graphs(16)
    p = TrainParams.from_dict(SMALL)
    a, ha = train(graphs, 8, p, progress=False)
    b, hb = train(graphs, 8, p, progress=False)
    assert ha == hb
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(va, vb), k


# ---------------------------------------------------------------- checkpoint


def test_checkpoint_round_trip_and_refusal(tmp_path):
    graphs = clustered_graphs(8)
    cfg = {**SMALL, "knowledge": {"move_below": 0.5}}
    p = TrainParams.from_dict(cfg)
    model, _ = train(graphs, 8, p, progress=False)
    params = trained_params(cfg, "all-MiniLM-L6-v2", 8)
    path = tmp_path / "encoder.pt"
    save_checkpoint(model, params, path)
    loaded = load_checkpoint(path, params)
    assert torch.equal(encode(loaded, graphs).nodes[0], encode(model, graphs).nodes[0])
    # the post-hoc knowledge rule is not part of what a checkpoint must match
    load_checkpoint(path, trained_params({**cfg, "knowledge": {"move_below": 0.1}},
                                         "all-MiniLM-L6-v2", 8))
    with pytest.raises(GalaError, match=r"tricl\.epochs \(3 in the checkpoint, 9 now\)"):
        load_checkpoint(path, trained_params({**cfg, "epochs": 9}, "all-MiniLM-L6-v2", 8))
    with pytest.raises(GalaError, match="text_model"):
        load_checkpoint(path, trained_params(cfg, "other-model", 8))
    with pytest.raises(GalaError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "missing.pt", params)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(GalaError, match="not a readable TriCL checkpoint"):
        load_checkpoint(tmp_path / "junk.pt", params)


def test_checkpoint_keeps_node_skip(tmp_path):
    graphs = clustered_graphs(8)
    cfg = {**SMALL, "node_skip": True}
    model, _ = train(graphs, 8, TrainParams.from_dict(cfg), progress=False)
    assert any(k.endswith("node_self.weight") for k in model.state_dict())
    params = trained_params(cfg, "all-MiniLM-L6-v2", 8)
    save_checkpoint(model, params, tmp_path / "encoder.pt")
    loaded = load_checkpoint(tmp_path / "encoder.pt", params)
    assert torch.equal(encode(loaded, graphs).nodes[3], encode(model, graphs).nodes[3])
    with pytest.raises(GalaError, match=r"tricl\.node_skip \(True in the checkpoint, False now\)"):
        load_checkpoint(tmp_path / "encoder.pt",
                        trained_params({**cfg, "node_skip": False}, "all-MiniLM-L6-v2", 8))


# ---------------------------------------------------------------- texts


def test_node_and_hyperedge_texts():
    p = text_params()
    text = node_text("cookie", ["burnt", "ontop table.n.02_1"], {"burnt": 0.9,
                                                                  "ontop table.n.02_1": 0.1}, p)
    assert text == "cookie, burnt (counterfactual), ontop table"
    assert node_text("cookie", ["burnt"], {"burnt": None}, p) == "cookie, burnt"  # unscored
    assert node_text("cookie", [], {}, p) == "cookie"
    assert node_text("", [], {}, p) == ""
    assert hyperedge_text("kitchen counter", p) == "kitchen counter"
    assert hyperedge_text(None, p) == ""
    assert readable_attribute("inside cabinet.n.01_2") == "inside cabinet"
    assert readable_attribute("not open") == "not open"
    with pytest.raises(ConfigError, match="counterfactual_threshold"):
        TextParams.from_dict({**conf_section("tricl.texts"), "counterfactual_threshold": 2})
    with pytest.raises(ConfigError, match="hyperedge must contain"):
        TextParams.from_dict({**conf_section("tricl.texts"), "hyperedge": "an area"})


def test_each_distinct_text_is_encoded_once():
    calls = []

    def fake(texts):
        calls.append(list(texts))
        return np.array([[len(t), 1.0] for t in texts])

    out = encode_distinct(["a", "bb", "a", ""], fake)
    assert calls == [["", "a", "bb"]]
    assert out.tolist() == [[1, 1], [2, 1], [1, 1], [0, 1]]


# ---------------------------------------------------------------- knowledge G_k


def test_refine_moves_merges_and_drops():
    areas = [Area("e0", "kitchen", [0, 1]), Area("e1", "bath", [2]), Area("e2", "hall", [3])]
    scores = np.array([[0.9, 0.1, 0.1],
                       [0.2, 0.8, 0.1],   # low in its own area, much better in e1: moves
                       [0.1, 0.9, 0.2],
                       [0.1, 0.2, 0.9]])
    emb = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])  # e1 and e2 coincide: merge
    r = refine(4, areas, scores, emb, RefineRule(0.5, 0.1, 0.95))
    assert r.n_moved == 1 and r.n_merged == 1
    assert [(a.area_id, a.label, a.members) for a in r.areas] == [
        ("e0", "kitchen", [0]), ("e1+e2", "bath", [1, 2, 3])]
    # without a margin to gain, nothing moves; nothing merges below the cosine
    r = refine(4, areas, scores, emb, RefineRule(0.5, 0.7, 1.01))
    assert r.n_moved == 0 and r.n_merged == 0 and len(r.areas) == 3
    # an area emptied by moves is dropped
    r = refine(2, [Area("e0", "a", [0]), Area("e1", "b", [1])], np.array([[0.1, 0.9],
                                                                           [0.1, 0.9]]),
               np.eye(2), RefineRule(0.5, 0.1, 0.95))
    assert [a.area_id for a in r.areas] == ["e1"] and r.n_moved == 1
    assert refine(3, [], np.zeros((3, 0)), np.zeros((0, 4)), RefineRule(0.5, 0.1, 0.95)).areas == []


def _scalar_refine(n_objects, areas, scores, hyperedge_emb, p):
    """The rule as first written, one object at a time: the oracle of the vectorised refine."""
    m = len(areas)
    if m == 0:
        return [], 0, 0
    member = np.zeros((n_objects, m), dtype=bool)
    for j, area in enumerate(areas):
        member[area.members, j] = True
    target = {}
    for i in range(n_objects):
        own, other = np.flatnonzero(member[i]), np.flatnonzero(~member[i])
        if len(other) == 0:
            continue
        best_other = int(other[np.argmax(scores[i, other])])
        if len(own) == 0:
            target[i] = best_other
            continue
        s_own = float(scores[i, own].max())
        if s_own < p.move_below and scores[i, best_other] >= s_own + p.move_margin:
            target[i] = best_other
    members = [[i for i in a.members if i not in target] for a in areas]
    for i, j in sorted(target.items()):
        members[j].append(i)
    unit = hyperedge_emb / np.maximum(np.linalg.norm(hyperedge_emb, axis=1, keepdims=True), 1e-12)
    cosine = unit @ unit.T
    parent = list(range(m))

    def find(k):
        while parent[k] != k:
            k = parent[k]
        return k

    for j in range(m):
        for k in range(j + 1, m):
            if cosine[j, k] >= p.merge_cosine:
                a, b = find(j), find(k)
                if a != b:
                    parent[max(a, b)] = min(a, b)
    groups = {}
    for j in range(m):
        groups.setdefault(find(j), []).append(j)
    refined, n_merged = [], 0
    for root in sorted(groups):
        parts = groups[root]
        objects = sorted({i for j in parts for i in members[j]})
        if not objects:
            continue
        nonempty = [j for j in parts if members[j]]
        n_merged += len(nonempty) - 1
        largest = max(nonempty, key=lambda j: (len(members[j]), -j))
        refined.append(("+".join(areas[j].area_id for j in nonempty), areas[largest].label,
                        objects, [q for j in nonempty for q in (areas[j].parts or [j])]))
    return refined, len(target), n_merged


def _as_tuples(r):
    return [(a.area_id, a.label, a.members, a.parts) for a in r.areas], r.n_moved, r.n_merged


@pytest.mark.parametrize("seed", range(40))
def test_vectorised_refine_matches_the_scalar_rule(seed):
    """Random scenes with ties, -inf scores, objects in no area or in every area, and
    thresholds on float32 boundaries: refine and refine_all give the scalar rule's areas,
    members, parts and counts exactly."""
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(0, 9)), int(rng.integers(1, 6))
    member = rng.random((n, m)) < 0.35
    if n:
        member[0] = True  # in every area: never moves
    areas = [Area(f"e{j}", rng.choice(["kitchen", "bath", None]),
                  [int(i) for i in np.flatnonzero(member[:, j])], [j]) for j in range(m)]
    scores = rng.choice(np.float32([0.1, 0.3, 0.5, 0.7, 0.9, -np.inf]), size=(n, m))
    scores[rng.random((n, m)) < 0.3] = rng.random() if rng.random() < 0.5 else np.float32(0.3)
    emb = rng.normal(size=(m, 3)).astype(np.float32)
    emb[rng.random(m) < 0.4] = emb[0]  # coinciding hyperedges merge
    # 0.300000015 rounds to float32(0.3): float64 and float32 comparisons disagree on it
    rules = [RefineRule(b, g, c) for b in (0.0, 0.3, 0.300000015, 0.6, 1.0)
             for g in (0.0, 0.1, 0.2, 0.0000000149) for c in (0.5, 0.99, 1.01)]
    truth = [rng.choice(["kitchen", "bath", "hall", None]) for _ in range(n)]
    scene = SceneKnowledge(n, areas, scores, emb, truth, "a")
    covers = lambda label, room: label is not None and room is not None and (  # noqa: E731
        label == room or (label, room) == ("kitchen", "hall"))
    hits = rule_hits(scene, rules, covers)
    for r, (rule, together) in enumerate(zip(rules, refine_all(scene, rules))):
        expected = _scalar_refine(n, areas, scores, emb, rule)
        assert _as_tuples(refine(n, areas, scores, emb, rule)) == expected
        assert _as_tuples(together) == expected
        assert tuple(hits[r]) == area_hits(together.areas, truth, covers)


def test_memberships_name_the_area_d_prefers_and_the_xml_carries_them():
    areas = [Area("e0", "kitchen", [0, 1], [0]), Area("e1+e2", "bath", [2], [1, 2])]
    scores = np.array([[0.9, 0.2, 0.1],
                       [0.3, 0.1, 0.7],   # D prefers e2, which is part of e1+e2
                       [0.1, 0.4, 0.6]])
    m = memberships(3, areas, scores)
    assert m[0] == Membership(0.9) and m[2] == Membership(0.6)
    assert m[1].preferred == "e1+e2" and m[1].own == pytest.approx(0.3)
    assert m[1].preferred_score == pytest.approx(0.7)
    nodes = [ObjectNode(f"o{i}", f"thing{i}", ()) for i in range(3)]
    root = ET.fromstring(to_xml("s", nodes, areas, m))
    objs = {o.get("id"): o for o in root.iter("object")}
    assert objs["o0"].get("d") == "0.90" and objs["o0"].get("prefers") is None
    assert objs["o1"].get("d") == "0.30" and objs["o1"].get("prefers") == "e1+e2"
    assert "d" not in ET.fromstring(to_xml("s", nodes, areas)).find(".//object").attrib


def test_the_rule_is_chosen_on_the_fit_scenes_and_scored_out_of_fold():
    """Scenes where D knows better than Step 1's labels: moving the misplaced object fixes
    its area label, so the rule that moves wins, and the held-out folds confirm it."""
    covers = lambda label, room: label == room  # noqa: E731
    scenes = []
    for k in range(6):
        areas = [Area("e0", "kitchen", [0, 1], [0]), Area("e1", "bath", [2], [1])]
        scores = np.array([[0.9, 0.1], [0.2, 0.8], [0.1, 0.9]])  # object 1 belongs in e1
        scenes.append(SceneKnowledge(3, areas, scores, np.eye(2), ["kitchen", "bath", "bath"],
                                     f"activity{k % 3}"))
    params = knowledge_params(move_below=[0.0, 0.5], move_margin=[0.1], merge_cosine=[1.01],
                              folds=3)
    rule, report = select_rule(scenes, params, covers)
    assert rule == RefineRule(0.5, 0.1, 1.01) and report["candidates"] == 2
    assert report["fit"]["before"] == pytest.approx(2 / 3, abs=1e-4)
    assert report["fit"]["after_oof"] == 1.0 and report["fit"]["folds"] == 3
    assert refined_accuracy(scenes, RefineRule(0.0, 0.1, 1.01), covers)["after"] == \
        pytest.approx(2 / 3, abs=1e-4)
    # where refinement cannot help, the first (cautious) candidate stays: no refinement
    flat = [SceneKnowledge(3, sc.areas, np.full((3, 2), 0.5), np.eye(2), sc.truth, sc.group)
            for sc in scenes]
    assert select_rule(flat, params, covers)[0] == RefineRule(0.0, 0.1, 1.01)
    assert area_hits(scenes[0].areas, [None, None, "bath"], covers) == (1, 1)


_text = st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=12)


# every character class, the escaped ones (& < > " \r \n \t) often
_xml_text = st.text(st.one_of(st.sampled_from('&<>"\r\n\t \'#;'),
                              st.characters(blacklist_categories=("Cs",))), max_size=8)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(_xml_text, st.lists(st.tuples(st.one_of(st.none(), _xml_text),
                                                        st.booleans()), max_size=3)),
                min_size=0, max_size=4),
       st.lists(st.tuples(st.one_of(st.none(), _xml_text), st.booleans()), max_size=4),
       _xml_text, st.booleans(), st.data())
def test_to_xml_writes_what_elementtree_writes(objects, area_specs, sample, with_m, data):
    from gala_core.tricl.knowledge import _to_xml_etree

    nodes = [ObjectNode(f"o{i}{label}", label, tuple(attrs))
             for i, (label, attrs) in enumerate(objects)]
    areas = [Area(f"e{j}{label or ''}", label,
                  data.draw(st.lists(st.integers(0, len(nodes) - 1), max_size=3))
                  if nodes and not empty else [])
             for j, (label, empty) in enumerate(area_specs)]
    member = None
    if with_m:
        member = [data.draw(st.one_of(st.none(), st.builds(
            Membership, st.floats(-2, 2), st.one_of(st.none(), _xml_text),
            st.none()))) for _ in nodes]
    assert to_xml(sample, nodes, areas, member) == _to_xml_etree(sample, nodes, areas, member)




@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(_text, st.lists(st.tuples(_text, st.booleans()), max_size=3)),
                min_size=0, max_size=5),
       st.lists(st.one_of(st.none(), _text), min_size=1, max_size=3), st.data())
def test_xml_round_trips_areas_objects_attributes(objects, labels, data):
    nodes = [ObjectNode(f"obj_{i}", label, tuple(attrs)) for i, (label, attrs) in enumerate(objects)]
    areas = [Area(f"e{j}", lab, data.draw(st.lists(st.integers(0, max(0, len(nodes) - 1)),
                                                   unique=True)) if nodes else [])
             for j, lab in enumerate(labels)]
    root = ET.fromstring(to_xml("scene/act/0/sample_0", nodes, areas))
    assert root.tag == "hypergraph" and root.get("sample") == "scene/act/0/sample_0"
    assert [a.get("id") for a in root] == [a.area_id for a in areas]
    for area_el, area in zip(root, areas):
        assert area_el.get("label") == (area.label or None)
        assert [o.get("id") for o in area_el] == [nodes[i].object_id for i in area.members]
        for obj_el, i in zip(area_el, area.members):
            assert obj_el.get("label") == nodes[i].label
            got = [((a.text or ""), a.get("counterfactual") == "true") for a in obj_el]
            assert got == [(t, f) for t, f in nodes[i].attributes]


# ---------------------------------------------------------------- the stage


BDDL = """(define (problem p_0) (:domain igibson)
 (:objects table.n.02_1 - table.n.02 cookie.n.01_1 cookie.n.01_2 - cookie.n.01
  sink.n.01_1 - sink.n.01 cup.n.01_1 - cup.n.01 agent.n.01_1 - agent.n.01)
 (:init (inroom table.n.02_1 {r1}) (ontop cookie.n.01_1 table.n.02_1)
  (ontop cookie.n.01_2 table.n.02_1) (burnt cookie.n.01_1) (inroom sink.n.01_1 {r2})
  (inside cup.n.01_1 sink.n.01_1) (onfloor agent.n.01_1 floor.n.01_1))
 (:goal (burnt ?cookie.n.01_1)))"""


def synthetic_project(tmp_path, n_samples: int = 12):
    """samples / objects / hyperedges / incidence / areas / attribute_scores for tiny scenes:
    a table with two cookies and a sink with a cup, in rooms that vary per sample."""
    rooms = ["kitchen", "bathroom", "garage"]
    samples, objects, edges, incidence, areas, scores = [], [], [], [], [], []
    for k in range(n_samples):
        sid = f"scene_{k}/act_{k % 4}/0/sample_0"
        split = "train" if k % 4 < 3 else "val"
        r1, r2 = rooms[k % 3], rooms[(k + 1) % 3]
        samples.append({c: None for c in schema.SAMPLES.names} | {
            "sample_id": sid, "split": split, "split_source": "activities.txt",
            "scene": f"scene_{k}", "activity": f"act_{k % 4}", "variant": "normal",
            "variant_index": 0, "task": "", "frames": [], "gold_1": [], "gold_2": [],
            "gpt4v_plan": [], "gemini_plan": [], "bddl_path": None,
            "bddl": BDDL.format(r1=r1, r2=r2), "bddl_ok": True, "sources": [],
            "warnings": [], "problems": []})
        objs = [("table.n.02_1", "table", [f"inroom {r1}"]),
                ("cookie.n.01_1", "cookie", ["ontop table.n.02_1", "burnt"]),
                ("cookie.n.01_2", "cookie", ["ontop table.n.02_1"]),
                ("sink.n.01_1", "sink", [f"inroom {r2}"]),
                ("cup.n.01_1", "cup", ["inside sink.n.01_1"])]
        for oid, label, attrs in objs:
            objects.append({"sample_id": sid, "object_id": oid, "label": label,
                            "category": None, "attributes": attrs, "frame": None, "bbox": None,
                            "x": 0.0, "y": 0.0, "score": 1.0, "backend": "scene_graph"})
            for a in attrs:
                scores.append({"sample_id": sid, "object_id": oid, "attribute": a,
                               "r": 0.9 if a == "burnt" else 0.0, "backend": "embedding",
                               "problem": None})
        groups = [[0, 1, 2], [3, 4]] if k % 2 else [[0, 1, 2], [3], [4]]
        for j, members in enumerate(groups):
            eid = f"{sid}#e{j}"
            edges.append({"sample_id": sid, "hyperedge_id": eid, "cluster": j,
                          "size": len(members), "centroid_x": 0.0, "centroid_y": 0.0,
                          "member_ids": [objs[i][0] for i in members],
                          "member_labels": [objs[i][1] for i in members], "is_noise": False})
            incidence.extend({"sample_id": sid, "object_id": objs[i][0], "hyperedge_id": eid,
                              "weight": 1.0} for i in members)
            areas.append({"sample_id": sid, "hyperedge_id": eid,
                          "area_label": None if j == 2 else f"{objs[members[0]][1]} area",
                          "confidence": 1.0, "backend": "embedding", "prompt": None,
                          "raw_output": None, "problem": None})
    paths = {}
    for name, rows in (("samples", samples), ("objects", objects), ("hyperedges", edges),
                       ("incidence", incidence), ("areas", areas),
                       ("attribute_scores", scores)):
        paths[name] = tmp_path / f"{name}.parquet"
        write_table(rows, paths[name], schema.ARTIFACTS[name])
    return paths


def hash_embed(texts):
    """A deterministic stand-in for E_θ: bag of hashed words, the empty text -> zeros."""
    out = np.zeros((len(texts), 32), dtype=np.float32)
    for i, t in enumerate(texts):
        for w in t.replace(",", " ").split():
            out[i, sum(map(ord, w)) % 32] += 1.0
    return out


def run_stage(paths, out, params, checkpoint=None):
    from gala_core.pipeline.tricl_encode import tricl_encode

    return tricl_encode(params, paths["objects"], paths["hyperedges"], paths["incidence"],
                        paths["areas"], paths["attribute_scores"], paths["samples"], out,
                        out / "metrics.json", checkpoint_in=checkpoint, embed=hash_embed,
                        progress=False)


def stage_params(**over):
    from gala_core.config import select_benchmark
    from gala_core.params import compose
    from tests.support.paths import REPO_ROOT

    params = select_benchmark(compose(REPO_ROOT / "conf"), "demo")
    params["tricl"].update({**SMALL, "epochs": 5, **over})
    return params


def test_stage_writes_every_artifact_and_is_deterministic(tmp_path):
    paths = synthetic_project(tmp_path)
    params = stage_params()
    metrics = run_stage(paths, tmp_path / "a", params)
    run_stage(paths, tmp_path / "b", params)
    for name in ("node_embeddings.parquet", "hyperedge_embeddings.parquet", "membership.parquet",
                 "knowledge.parquet", "encoder.pt", "live/plots/metrics/L.tsv"):
        a = (tmp_path / "a" / name).read_bytes()
        assert a == (tmp_path / "b" / name).read_bytes(), name
    nodes = pq.read_table(tmp_path / "a" / "node_embeddings.parquet")
    assert nodes.num_rows == 60 and nodes.schema.field("node_emb").type.list_size == 16
    assert "cookie, ontop table, burnt (counterfactual)" in nodes.column("text").to_pylist()
    membership = pq.read_table(tmp_path / "a" / "membership.parquet").to_pylist()
    assert sum(r["member"] for r in membership) == 60  # every incidence
    assert all(0.0 < r["score"] < 1.0 for r in membership)
    knowledge = pq.read_table(tmp_path / "a" / "knowledge.parquet").to_pylist()
    assert len(knowledge) == 12
    root = ET.fromstring(knowledge[0]["hypergraph_xml"])
    assert [a.get("label") for a in root] == ["table area", "sink area", None]
    burnt = root.find(".//object[@id='cookie.n.01_1']/attribute[@counterfactual='true']")
    assert burnt is not None and burnt.text == "burnt"
    gk = ET.fromstring(knowledge[0]["knowledge_xml"])
    # G_k carries D's membership of every object; the planner's features are aligned with it
    assert all(0.0 <= float(o.get("d")) <= 1.0 for o in gk.iter("object"))
    row = knowledge[0]
    n = len(row["object_ids"])
    assert n == 5 and all(len(row[c]) == n for c in ("object_areas", "membership",
                                                      "preferred_area", "preferred_score",
                                                      "node_features", "area_features"))
    width = params["tricl"]["planner_dim"]
    assert {len(v) for v in row["node_features"] + row["area_features"]} == {width}
    assert all((p is None) == (a is None) for p, a in zip(row["preferred_score"],
                                                           row["preferred_area"]))
    refinement = metrics["knowledge"]["refinement"]
    assert refinement["candidates"] == 32 and set(refinement["rule"]) == {
        "move_below", "move_margin", "merge_cosine"}
    assert 0.0 <= refinement["fit"]["before"] <= 1.0 and refinement["fit"]["objects"] > 0
    assert set(refinement) >= {"val"} and refinement["val"]["objects"] == 15
    assert set(metrics["probe"]) == {"train", "train_cv", "val"}
    assert {"tricl", "text", "n"} <= set(metrics["probe"]["val"])
    assert metrics["probe"]["val"]["n"] == 15
    assert set(metrics["loss"]) == {"n", "g", "m", "loss"}
    live = tmp_path / "a" / "live" / "plots" / "metrics"
    assert sorted(p.name for p in live.iterdir()) == ["L.tsv", "L_g.tsv", "L_m.tsv", "L_n.tsv"]
    assert len((live / "L_m.tsv").read_text().splitlines()) == 1 + 5  # header + epochs


def test_a_rerun_reads_the_text_table_and_text_probe_from_its_cache(tmp_path, monkeypatch):
    """The stage's cache under the out dir: a second run on the same inputs never loads the
    text model and fits the text-only probe no more (the TriCL probe again), and writes the
    same bytes and metrics; changed texts miss the cache and load the model."""
    import gala_core.embeddings as embeddings
    import gala_core.tricl.probe as probe
    import gala_core.tricl.texts as texts
    from gala_core.pipeline.tricl_encode import tricl_encode

    loads, fits = [], []

    class FakeEmbedder:
        encode = staticmethod(hash_embed)

        def __init__(self, model_dir=None):
            loads.append(model_dir)

    real_probe = probe.probe_accuracy

    def counted_probe(*args, **kwargs):
        fits.append(1)
        return real_probe(*args, **kwargs)

    monkeypatch.setattr(embeddings, "TextEmbedder", FakeEmbedder)
    monkeypatch.setattr(texts, "model_fingerprint", lambda model_dir=None: "fake-model")
    monkeypatch.setattr(probe, "probe_accuracy", counted_probe)
    paths = synthetic_project(tmp_path)
    params = stage_params(epochs=2)

    def run(out):
        return tricl_encode(params, paths["objects"], paths["hyperedges"], paths["incidence"],
                            paths["areas"], paths["attribute_scores"], paths["samples"], out,
                            out / "metrics.json", progress=False)

    first = run(tmp_path / "out")
    assert len(loads) == 1 and len(fits) == 2
    saved = {name: (tmp_path / "out" / name).read_bytes() for name in (
        "node_embeddings.parquet", "hyperedge_embeddings.parquet", "membership.parquet",
        "knowledge.parquet", "encoder.pt", "metrics.json")}
    assert sorted(p.name for p in (tmp_path / "out" / ".cache").iterdir()) == [
        "text_embeddings.npz", "text_probe.json"]
    assert run(tmp_path / "out") == first
    assert len(loads) == 1 and len(fits) == 3  # no model, only the TriCL probe refitted
    for name, data in saved.items():
        assert (tmp_path / "out" / name).read_bytes() == data, name
    # other texts: the cached table does not fit them, so the model is loaded
    run_params = params
    params = {**run_params, "tricl": {**run_params["tricl"], "texts": {
        **run_params["tricl"]["texts"], "separator": " ; "}}}
    run(tmp_path / "out")
    assert len(loads) == 2 and len(fits) == 5


def test_the_text_probe_in_a_second_process_gives_the_same_metrics(tmp_path, monkeypatch):
    """On a large set the text-only probe runs in a spawned process beside training: the
    stage then fits only the TriCL probe itself and writes the metrics of the in-process run,
    byte for byte."""
    import gala_core.pipeline.tricl_encode as stage
    import gala_core.tricl.probe as probe

    fits = []
    real_probe = probe.probe_accuracy

    def counted_probe(*args, **kwargs):
        fits.append(1)
        return real_probe(*args, **kwargs)

    monkeypatch.setattr(probe, "probe_accuracy", counted_probe)
    paths = synthetic_project(tmp_path)
    params = stage_params(epochs=2)

    def run(out, beside_from):
        monkeypatch.setattr(stage, "BESIDE_TRAINING_MIN_NODES", beside_from)
        stage.tricl_encode(params, paths["objects"], paths["hyperedges"], paths["incidence"],
                           paths["areas"], paths["attribute_scores"], paths["samples"], out,
                           out / "metrics.json", embed=hash_embed, progress=False)
        return (out / "metrics.json").read_bytes()

    here = run(tmp_path / "here", beside_from=10**9)
    assert len(fits) == 2
    beside = run(tmp_path / "beside", beside_from=0)
    assert len(fits) == 3  # only the TriCL probe in this process
    assert beside == here and b'"text"' in beside


def test_cached_encoder_keys_on_model_and_texts(tmp_path):
    from gala_core.tricl.texts import CachedEncoder

    calls = []

    def load():
        calls.append(1)
        return hash_embed

    path = tmp_path / "cache" / "t.npz"
    enc = CachedEncoder(path, lambda: "m1", load)
    a = enc(["a b", "c"])
    assert enc.hit is False and np.array_equal(a, hash_embed(["a b", "c"]))
    assert np.array_equal(enc(["a b", "c"]), a) and enc.hit is True and len(calls) == 1
    assert CachedEncoder(path, lambda: "m2", load)(["a b", "c"]) is not None
    assert len(calls) == 2  # another model's fingerprint: a miss
    path.write_bytes(b"not an npz")
    assert np.array_equal(CachedEncoder(path, lambda: "m2", load)(["c"]), hash_embed(["c"]))
    assert len(calls) == 3  # a damaged cache is a miss, rewritten
    assert CachedEncoder(path, lambda: "m2", load)(["c"]) is not None and len(calls) == 3


def test_stage_rows_carry_their_own_texts_embedding(tmp_path):
    """Each node and hyperedge row's text_emb is E_θ of that row's own text (the distinct-text
    table is indexed right), membership lists every node x hyperedge of a sample."""
    paths = synthetic_project(tmp_path)
    run_stage(paths, tmp_path / "a", stage_params(epochs=1))
    for name in ("node_embeddings.parquet", "hyperedge_embeddings.parquet"):
        rows = pq.read_table(tmp_path / "a" / name).to_pylist()
        texts = [r["text"] for r in rows]
        assert np.array_equal(np.array([r["text_emb"] for r in rows], np.float32),
                              hash_embed(texts)), name
    nodes = pq.read_table(tmp_path / "a" / "node_embeddings.parquet").to_pylist()
    edges = pq.read_table(tmp_path / "a" / "hyperedge_embeddings.parquet").to_pylist()
    member = pq.read_table(tmp_path / "a" / "membership.parquet").to_pylist()
    sid = nodes[0]["sample_id"]
    pairs = [(r["object_id"], r["hyperedge_id"]) for r in member if r["sample_id"] == sid]
    assert pairs == [(n["object_id"], e["hyperedge_id"]) for n in nodes
                     if n["sample_id"] == sid for e in edges if e["sample_id"] == sid]


def test_stage_text_residual_and_the_planner_projections(tmp_path):
    """tricl.text_residual: w_i and d_j carry their own text input beside the encoder's output;
    the planner's node features are the in-memory PCA of train's w_i, row for row (the second,
    streamed pass reads w_i back aligned); tricl.planner_fit_rows: a cap that does not bind
    leaves knowledge.parquet's bytes, one that binds keeps the features' width."""
    from gala_core.tricl.features import fit_projection

    paths = synthetic_project(tmp_path)
    run_stage(paths, tmp_path / "r", stage_params(epochs=1, text_residual=True))
    for name, column in (("node_embeddings", "node_emb"), ("hyperedge_embeddings",
                                                           "hyperedge_emb")):
        table = pq.read_table(tmp_path / "r" / f"{name}.parquet")
        assert table.schema.field(column).type.list_size == 16 + 32, name
        emb = np.array(table.column(column).to_pylist(), np.float32)
        assert np.array_equal(emb[:, 16:], np.array(table.column("text_emb").to_pylist(),
                                                    np.float32)), name
    runs = {}
    for name, cap in (("all", 0), ("wide", 1000), ("capped", 10)):
        run_stage(paths, tmp_path / name, stage_params(epochs=1, planner_fit_rows=cap))
        runs[name] = pq.read_table(tmp_path / name / "knowledge.parquet").to_pylist()
    assert (tmp_path / "all" / "knowledge.parquet").read_bytes() == \
        (tmp_path / "wide" / "knowledge.parquet").read_bytes()
    nodes = pq.read_table(tmp_path / "all" / "node_embeddings.parquet").to_pylist()
    w = np.array([r["node_emb"] for r in nodes], np.float32)
    train = np.array([r["split"] == "train" for r in nodes])
    width = stage_params()["tricl"]["planner_dim"]
    projection = fit_projection(w[train].astype(np.float64), width)
    features = np.array([f for r in runs["all"] for f in r["node_features"]], np.float32)
    expected = np.round(projection.transform(w), 5).astype(np.float32)
    assert features.shape == expected.shape and np.allclose(features, expected, atol=2e-5)
    capped = [f for r in runs["capped"] for f in r["node_features"] + r["area_features"]]
    assert {len(f) for f in capped} == {width}
    assert capped != [f for r in runs["all"] for f in r["node_features"] + r["area_features"]]


def test_stage_encodes_from_checkpoint_and_refuses_other_params(tmp_path):
    paths = synthetic_project(tmp_path)
    params = stage_params()
    run_stage(paths, tmp_path / "a", params)
    ckpt = tmp_path / "a" / "encoder.pt"
    run_stage(paths, tmp_path / "c", params, checkpoint=ckpt)
    assert (tmp_path / "a" / "node_embeddings.parquet").read_bytes() == \
        (tmp_path / "c" / "node_embeddings.parquet").read_bytes()
    with pytest.raises(GalaError, match=r"tricl\.lr"):
        run_stage(paths, tmp_path / "d", stage_params(lr=0.1), checkpoint=ckpt)
    with pytest.raises(ConfigError, match="no instances in tricl.train_splits"):
        run_stage(paths, tmp_path / "e", stage_params(train_splits=["test"]))


def test_probe_reads_rooms_from_informative_features_only():
    from gala_core.tricl.probe import probe_accuracy

    rng = np.random.default_rng(0)
    n = 300
    rooms = rng.choice(["kitchen", "bathroom", "garage"], size=n)
    splits = np.where(np.arange(n) < 200, "train", "val")
    groups = [f"act_{k % 10}" for k in range(n)]
    onehot = (rooms[:, None] == np.array(["kitchen", "bathroom", "garage"])).astype(float)
    informative = np.hstack([onehot, rng.normal(size=(n, 5))]) + rng.normal(size=(n, 8)) * 0.1
    noise = rng.normal(size=(n, 8))
    good = probe_accuracy(informative, list(rooms), list(splits), groups, C=[0.1, 1.0])
    bad = probe_accuracy(noise, list(rooms), list(splits), groups, C=[0.1, 1.0])
    assert good["val"]["accuracy"] > 0.95 and good["train_cv"]["accuracy"] > 0.95
    assert bad["val"]["accuracy"] < 0.55
    assert good["val"]["n"] == 100 and good["val"]["C"] in (0.1, 1.0)
    missing = probe_accuracy(informative, [None] * n, list(splits), groups)
    assert missing["val"]["accuracy"] is None
    with pytest.raises(ConfigError, match="tricl.probe.C"):
        probe_accuracy(informative, list(rooms), list(splits), groups, C=[0.0])


def test_probe_cap_fits_on_a_seeded_sample_and_scores_every_node():
    from gala_core.tricl.probe import Features, probe_accuracy

    rng = np.random.default_rng(1)
    n = 600
    rooms = rng.choice(["kitchen", "bathroom"], size=n)
    splits = np.where(np.arange(n) < 400, "train", "val")
    groups = [f"act_{k % 12}" for k in range(n)]
    feats = (rooms[:, None] == np.array(["kitchen", "bathroom"])).astype(float) \
        + rng.normal(size=(n, 2)) * 0.3
    full = probe_accuracy(feats, list(rooms), list(splits), groups, C=[0.1, 1.0])
    same = probe_accuracy(feats, list(rooms), list(splits), groups, C=[0.1, 1.0],
                          max_fit_nodes=400)  # the cap does not bind: the same probe
    assert same == full and "fit_nodes" not in full["train_cv"]

    def scan():  # the same rows read back in blocks, as from a Parquet column
        for first in range(0, n, 64):
            yield first, feats[first:first + 64].astype(np.float32)

    capped = probe_accuracy(Features(scan=scan), list(rooms), list(splits), groups,
                            C=[0.1, 1.0], max_fit_nodes=100, seed=3)
    again = probe_accuracy(Features(feats.astype(np.float32)), list(rooms), list(splits),
                           groups, C=[0.1, 1.0], max_fit_nodes=100, seed=3)
    assert capped == again  # streamed and in-memory features, one seeded sample
    assert capped["train_cv"]["fit_nodes"] == 100 and capped["val"]["n"] == 200
    assert capped["val"]["accuracy"] > 0.9


def test_stage_rejects_unknown_params(tmp_path):
    paths = synthetic_project(tmp_path, n_samples=4)
    with pytest.raises(ConfigError, match="unknown parameter 'tricl.epoch'"):
        run_stage(paths, tmp_path / "x", stage_params(epoch=3))


def test_planner_projection_keeps_its_width_when_the_fit_split_has_fewer_rows():
    """A handful of detections (two hyperedges on train) still gives tricl.planner_dim columns:
    the tiny planner's feature block is as wide as the param says, the rest zero."""
    from gala_core.tricl.features import fit_projection

    rng = np.random.default_rng(0)
    train_nodes, train_edges = rng.normal(size=(5, 8)), rng.normal(size=(2, 8))
    val_nodes, val_edges = rng.normal(size=(3, 8)), rng.normal(size=(4, 8))
    node_p, edge_p = fit_projection(train_nodes, 6), fit_projection(train_edges, 6)
    nodes, edges = node_p.transform(val_nodes), edge_p.transform(val_edges)
    assert nodes.shape == (3, 6) and edges.shape == (4, 6)
    assert np.all(edges[:, 2:] == 0) and np.any(edges[:, :2] != 0)  # 2 train rows: 2 components
    assert np.all(nodes[:, 5:] == 0) and np.any(nodes[:, :5] != 0)
    assert edge_p.transform(np.zeros((0, 8))).shape == (0, 6)
    nothing = fit_projection(np.zeros((0, 0)), 6)  # no train rows at all: zeros, as wide
    assert np.all(nothing.transform(val_edges) == 0) and nothing.transform(val_edges).shape == (4, 6)
