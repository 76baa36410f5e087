"""provenance.stamp(): the CPU model and the kernels in use are recorded as the system reports
them, and every results file carries them."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from gala_core import provenance

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse4_2 avx fma avx2 sha_ni
processor\t: 1
model name\t: other
flags\t\t: fpu
"""


def test_cpuinfo_reads_the_first_processor(tmp_path):
    path = tmp_path / "cpuinfo"
    path.write_text(CPUINFO)
    model, flags = provenance.cpuinfo(path)
    assert model == "AMD EPYC 7B13"
    assert flags == ["fpu", "sse4_2", "avx", "fma", "avx2", "sha_ni"]
    assert provenance.cpuinfo(tmp_path / "missing") == (None, [])


@pytest.mark.skipif(not os.path.isfile("/proc/cpuinfo"), reason="needs Linux /proc/cpuinfo")
def test_stamp_records_this_cpu_and_its_kernels():
    import torch
    from threadpoolctl import threadpool_info

    cpu = provenance.stamp()["environment"]["cpu"]
    lines = open("/proc/cpuinfo").read().splitlines()
    model = next(ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name"))
    flags = next(ln.split(":", 1)[1].split() for ln in lines if ln.startswith("flags"))
    assert cpu["model"] == model
    assert cpu["vector_flags"] == [f for f in provenance.VECTOR_FLAGS if f in flags]
    assert cpu["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert cpu["torch_num_threads"] == torch.get_num_threads()
    assert f"BLAS_INFO={cpu['torch_blas']}," in torch.__config__.show()
    expected = sorted((lib["user_api"], lib["internal_api"], lib.get("architecture"),
                       lib["num_threads"]) for lib in threadpool_info())
    got = sorted((lib["user_api"], lib["internal_api"], lib["architecture"], lib["num_threads"])
                 for lib in cpu["threadpools"])
    assert got == expected and got  # numpy's BLAS at least
    assert {lib["user_api"] for lib in cpu["threadpools"]} >= {"blas"}


def test_forced_kernel_family_is_recorded(tmp_path):
    """Under ATEN_CPU_CAPABILITY=default torch runs its scalar kernels, and the stamp says so."""
    out = tmp_path / "r.json"
    code = ("from gala_core.provenance import write_results; import sys; "
            "write_results(sys.argv[1], {'x': 1})")
    env = {**os.environ, "ATEN_CPU_CAPABILITY": "default"}
    subprocess.run([sys.executable, "-c", code, str(out)], env=env, check=True)
    report = json.loads(out.read_text())
    cpu = report["environment"]["cpu"]
    assert cpu["torch_cpu_capability"] == "DEFAULT"
    assert cpu["kernel_env"]["ATEN_CPU_CAPABILITY"] == "default"
    assert report["x"] == 1 and report["git_revision"]


def test_write_results_keeps_a_reports_own_stamp_and_reformat_keeps_content(tmp_path):
    path = tmp_path / "r.json"
    provenance.write_results(path, {"git_revision": "abc123", "b": [1.5], "a": {"z": 1, "y": 2}})
    written = json.loads(path.read_text())
    assert written["git_revision"] == "abc123"  # stamped before a long run: kept
    assert written["environment"]["cpu"]["model"]  # the rest of the stamp is added
    # a hand-written file (indent 1, unsorted, no final newline) re-serialised: same content,
    # the writer's format
    old = tmp_path / "old.json"
    data = {"git_revision": "def456", "x": 0.1 + 0.2, "n": {"b": 1, "a": [None, True]}}
    old.write_text(json.dumps(data, indent=1))
    assert provenance.main(["--reformat", str(old)]) == 0
    assert old.read_text() == json.dumps(data, indent=2, sort_keys=True) + "\n"
    assert json.loads(old.read_text()) == data
    bad = tmp_path / "list.json"
    bad.write_text("[1]")
    with pytest.raises(SystemExit, match="list.json: a results file holds a JSON object"):
        provenance.main(["--reformat", str(bad)])
