"""D scored with the node's own incidence hidden (gala_core/tricl/masked.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gala_core.tricl import masked
from gala_core.tricl.models import TriCL
from gala_core.tricl.train import make_graph


def _graph(seed=0, n=6, m=3, dim=8):
    g = torch.Generator().manual_seed(seed)
    x, e = torch.randn(n, dim, generator=g), torch.randn(m, dim, generator=g)
    pairs = [(i, i % m) for i in range(n)] + [(0, 1)]  # node 0 in two hyperedges
    index = torch.tensor(pairs, dtype=torch.long).T.contiguous()
    return make_graph(x, e, index)


def test_masked_row_is_the_forward_without_that_nodes_incidences():
    torch.manual_seed(0)
    model = TriCL(8, 16, 16, 2)
    graph = _graph()
    got = masked.masked_scores(model, graph, batch_rows=7)  # several passes of copies
    index = graph.hyperedge_index
    for i in range(graph.x.size(0)):
        alone = make_graph(graph.x, graph.e_attr, index[:, index[0] != i])
        expected = masked.unmasked_scores(model, alone)[i]
        np.testing.assert_allclose(got[i], expected, rtol=1e-5, atol=1e-6)
    # hiding the incidence changes what D reads: not the unmasked scores
    assert not np.allclose(got, masked.unmasked_scores(model, graph), atol=1e-4)


def test_membership_auroc_ranks_own_hyperedges_against_the_scenes_others():
    members = [np.array([[True, False, False], [False, True, False], [True, True, True]])]
    perfect = [np.array([[0.9, 0.1, 0.2], [0.3, 0.8, 0.1], [0.5, 0.5, 0.5]])]
    out = masked.membership_auroc(perfect, members)
    assert out == {"auroc": 1.0, "node_auroc": 1.0, "top1": 1.0, "nodes": 2, "pairs": 6}
    wrong = [np.array([[0.1, 0.9, 0.2], [0.3, 0.8, 0.1], [0.0, 0.0, 0.0]])]
    out = masked.membership_auroc(wrong, members)
    # node 0's own hyperedge is below both others (0), node 1's above both (1)
    assert out["top1"] == 0.5 and out["node_auroc"] == pytest.approx(0.5)
    # pooled: 3.5 of the 8 (positive, negative) pairs ordered (a tie counts a half)
    assert out["auroc"] == pytest.approx(3.5 / 8)
    assert masked.membership_auroc([np.ones((1, 1))], [np.ones((1, 1), bool)])["nodes"] == 0


def test_members_and_text_scores():
    graph = _graph()
    member = masked.members_of(graph)
    assert member.sum() == 7 and member[0].tolist() == [True, True, False]
    text = masked.text_scores(graph)
    assert text.shape == (6, 3) and np.abs(text).max() <= 1.0 + 1e-9
    # member_text: node i against the mean of hyperedge j's label and its members but i
    got = masked.member_text_scores(graph)
    x, e = graph.x.double().numpy(), graph.e_attr.double().numpy()
    for i in range(6):
        for j in range(3):
            rows = [x[k] for k in range(6) if member[k, j] and k != i] + [e[j]]
            mean = np.mean(rows, axis=0)
            want = x[i] @ mean / np.linalg.norm(x[i]) / np.linalg.norm(mean)
            assert got[i, j] == pytest.approx(want, abs=1e-9)


def test_the_stage_writes_masked_scores_under_the_option(tmp_path):
    """tricl.knowledge.scores: masked puts D's masked scores in membership.parquet (and so in
    G_k); unmasked, the default, keeps tricl-encode's scores as they were."""
    import pyarrow.parquet as pq

    from gala_core.tricl.instances import load_instances
    from gala_core.tricl.texts import TextParams
    from gala_core.tricl.train import load_checkpoint, trained_params
    from tests.test_tricl import hash_embed, run_stage, stage_params, synthetic_project

    paths = synthetic_project(tmp_path)
    outs = {}
    for mode in ("unmasked", "masked"):
        params = stage_params(epochs=2)
        params["tricl"]["knowledge"] = {**params["tricl"]["knowledge"], "scores": mode}
        run_stage(paths, tmp_path / mode, params)
        outs[mode] = pq.read_table(tmp_path / mode / "membership.parquet").to_pylist()
    assert [r["member"] for r in outs["masked"]] == [r["member"] for r in outs["unmasked"]]
    assert [r["score"] for r in outs["masked"]] != [r["score"] for r in outs["unmasked"]]
    # the masked rows are masked_scores of the stage's own encoder, instance by instance
    inst = load_instances(TextParams.from_dict(params["tricl"]["texts"]), paths["objects"],
                          paths["hyperedges"], paths["incidence"], paths["areas"],
                          paths["attribute_scores"], paths["samples"], hash_embed)
    model = load_checkpoint(tmp_path / "masked" / "encoder.pt",
                            trained_params(params["tricl"], "all-MiniLM-L6-v2", inst.in_dim))
    expected = np.concatenate([masked.masked_scores(model, inst.graphs[k]).reshape(-1)
                               for k in range(len(inst.graphs))])
    np.testing.assert_allclose([r["score"] for r in outs["masked"]], expected, atol=1e-6)


def test_input_paths_follow_load_instances_arguments(tmp_path):
    """The measure scripts call load_instances(text, *input_paths(data).values(), embed):
    INPUT_FILES must stay in its argument order, under the names finetune(graphs=) takes."""
    import inspect

    from gala_core.tricl.instances import INPUT_FILES, input_paths, load_instances

    args = list(inspect.signature(load_instances).parameters)[1:7]
    assert args == [f"{name}_path" for name in INPUT_FILES]
    assert list(INPUT_FILES) == ["objects", "hyperedges", "incidence", "areas", "scores",
                                 "samples"]
    assert input_paths(tmp_path)["scores"] == tmp_path / "attribute_scores.parquet"
