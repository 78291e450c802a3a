"""The same worlds on every x86-64 CPU (issue 24): the prepare stage writes the same bytes under other BLAS
kernels, numpy's SIMD dispatch cut to its baseline and glibc's libm without its FMA variants, and the renderer
calls nothing whose rounding depends on the CPU. Machine records name the CPU and the SIMD levels.

An AVX-512 CPU cannot be emulated on a smaller one, so what only such a CPU would run (numpy's SVML sin, cos,
arctan, ...) is kept off the rendering path by the source check below.
"""
import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from bss import cpu_pins

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "profiles" / "tiny.yaml"
SYNTHETIC = ROOT / "bss" / "data" / "synthetic"

# numpy's dispatch targets (all of __cpu_dispatch__ on x86-64: naming one the CPU lacks is allowed), OpenBLAS's
# oldest x86-64 kernel, glibc's libm without its FMA and AVX2 variants
BASELINE_ENV = {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR", "OPENBLAS_CORETYPE": "Nehalem",
                "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"}
PREPARE_AND_HASH = """
import hashlib, json, sys
from pathlib import Path
from numpy._core import _multiarray_umath as umath
from stages.prepare import prepare
out = {"dispatch": [t for t in umath.__cpu_dispatch__ if umath.__cpu_features__.get(t)]}
for world in ("cs", "k", "sn", "sun"):
    folder = Path(sys.argv[2]) / world
    prepare(world, sys.argv[1], folder / "prepared", folder / "contact_sheet.png", workers=1, progress=False)
    digest = hashlib.sha256()
    for f in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest.update(str(f.relative_to(folder)).encode() + b"\\0" + f.read_bytes())
    out[world] = digest.hexdigest()
print(json.dumps(out))
"""


def prepared_hashes(tmp: Path, env: dict) -> dict:
    """Prepare the four tiny worlds (shards, manifest, contact sheet) in a fresh process under `env`."""
    tmp.mkdir()
    done = subprocess.run([sys.executable, "-c", PREPARE_AND_HASH, str(TINY), str(tmp)], cwd=ROOT,
                          env={**os.environ, **env}, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_prepared_worlds_are_the_same_bytes_on_baseline_kernels(tmp_path):
    native = prepared_hashes(tmp_path / "native", {})
    baseline = prepared_hashes(tmp_path / "baseline", BASELINE_ENV)
    assert baseline["dispatch"] == [], "numpy's dispatch was not cut to its baseline"
    for world in ("cs", "k", "sn", "sun"):
        assert native[world] == baseline[world], f"{world}: other bytes on baseline kernels"


# CPU-dependent calls: BLAS (`@`, dot, linalg), numpy's transcendental ufuncs (SVML on AVX-512), libm via math
_CPU_DEPENDENT = re.compile(r"(?<![\w.])(np|numpy)\.(sin|cos|tan|arcsin|arccos|arctan2?|sinh|cosh|tanh|hypot|exp2?|"
                            r"expm1|log(1p|2|10)?|power|float_power|dot|vdot|inner|matmul|einsum|tensordot|"
                            r"linalg)\b|(?<![\w.])math\.(sin|cos|tan|asin|acos|atan2?|exp|log\w*|pow|hypot|radians)\b"
                            r"|[\w)\]] @ [\w(]|\*\* *[0-9.]*\.[0-9]")


@pytest.mark.parametrize("module", sorted(p.name for p in SYNTHETIC.glob("*.py") if p.name != "fpmath.py"))
def test_the_renderer_calls_nothing_whose_rounding_depends_on_the_cpu(module):
    code = [line.split("#", 1)[0] for line in (SYNTHETIC / module).read_text().splitlines()]
    found = [f"{module}:{i + 1}: {line.strip()}" for i, line in enumerate(code) if _CPU_DEPENDENT.search(line)]
    assert not found, "use bss.data.synthetic.fpmath instead:\n" + "\n".join(found)


def test_the_source_check_finds_what_it_forbids():
    for line in ("x = np.sin(a)", "d = rays @ R.T", "n = np.linalg.norm(v)", "math.atan2(y, x)", "y = x ** 0.5"):
        assert _CPU_DEPENDENT.search(line), line
    for line in ("s = fpmath.sin(a)", "x = np.floor(y)", "@dataclass(frozen=True)", "f = 2.0 ** k", "d ** 2"):
        assert not _CPU_DEPENDENT.search(line), line


def test_machine_record_names_the_cpu_and_the_simd_levels():
    import torch  # noqa: F401  (loaded: its level is reported)

    record = cpu_pins.machine_record()
    assert record["cpu_model"] and record["cores"] >= 1
    assert re.fullmatch(r"X86_V\d( \+\w+)*|\w+( \+\w+)*", record["numpy_simd"]), record["numpy_simd"]
    assert record["torch_simd"] in ("DEFAULT", "AVX2", "AVX512", "VSX", "ZVECTOR", "SVE256", "NEON")
    assert set(record["cpu_pins"]) <= set(cpu_pins.PINS)
    json.dumps(record)


def test_pins_are_set_before_torch_from_the_stages_params(tmp_path):
    """A stage process with `reproducible: true` runs on the pinned kernels and the cores; false leaves torch's
    choice; a variable set outside wins."""
    script = ("import os, sys; import stages; import torch; "
              "print(torch.backends.cpu.get_cpu_capability(), os.environ.get('ONEDNN_MAX_CPU_ISA'), "
              "os.environ.get('MKL_CBWR'), torch.get_num_threads())")
    clean = {k: v for k, v in os.environ.items() if k not in {*cpu_pins.PINS, "OMP_NUM_THREADS"}}

    def run(reproducible: bool, **env) -> list[str]:
        params = tmp_path / f"params_{reproducible}.yaml"
        params.write_text(TINY.read_text().replace("reproducible: true", f"reproducible: {str(reproducible).lower()}"))
        done = subprocess.run([sys.executable, "-c", script, "--params", str(params)], cwd=ROOT,
                              env={**clean, **env}, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout.split()

    cores = str(cpu_pins.usable_cores())
    pinned = run(True)
    assert pinned[1:] == ["AVX2", "AVX2", cores]
    assert pinned[0] in ("AVX2", "DEFAULT")  # AVX2, or the plain kernels on a CPU without it
    assert run(False)[1:3] == ["None", "None"]
    assert run(True, ATEN_CPU_CAPABILITY="default", OMP_NUM_THREADS="1")[0::3] == ["DEFAULT", "1"]


def test_a_stage_warns_when_it_runs_without_the_pins_it_was_asked_for(monkeypatch, capsys):
    for name in cpu_pins.PINS:
        monkeypatch.delenv(name, raising=False)
    assert cpu_pins.warn_if_unpinned(True)
    assert "reproducible: true" in capsys.readouterr().err
    assert not cpu_pins.warn_if_unpinned(False)
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "default")  # set by hand: the user's choice, no warning
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")
    monkeypatch.setenv("MKL_CBWR", "AVX2")
    assert not cpu_pins.warn_if_unpinned(True)
    assert capsys.readouterr().err == ""
