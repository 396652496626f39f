"""Generator: spec validation, symbolic identities, determinism, artifact checks, imports."""
import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import maximum_filter1d

from kinorrt.codegen.derive import derive
from kinorrt.codegen.pipeline import generate, generate_files
from kinorrt.codegen.spec import load_spec, parse_spec
from kinorrt.errors import ArtifactError, SpecError

REPO = Path(__file__).resolve().parents[2]
BUNDLED = ["double_integrator_2d", "double_integrator_3d", "quadrotor_10d",
           "double_integrator_drag_2d", "quadrotor_nonlinear", "quadrotor_10d_code",
           "single_integrator_2d", "cartpole_upright", "spring_mass_2d",
           "clohessy_wiltshire", "cartpole_nonlinear"]


def base_spec(**over):
    spec = {"name": "di1", "state": ["p", "v"], "input": ["a"], "A": [[0, 1], [0, 0]],
            "B": [[0], [1]], "R": [[1]], "sampled": ["p"], "free": ["v"]}
    spec.update(over)
    return spec


@pytest.mark.parametrize("over,field,pattern", [
    ({"A": [[0, 1]]}, "A", "expected shape 2x2"),
    ({"B": [[1], [0]]}, "A, B", "not controllable.*rank 1, expected 2"),
    ({"R": [[-1]]}, "R", "positive definite"),
    ({"R": [[1, 2]]}, "R", "expected shape 1x1"),
    ({"S": [[-1]]}, "S", "positive semi-definite"),
    ({"S": [[1, 0], [0, 1]]}, "S", "expected shape 1x1"),
    ({"free": []}, "free", "cover every state exactly once"),
    ({"free": ["v", "p"]}, "free", "exactly once"),
    ({"sampled": ["q"]}, "sampled", "not a state name"),
    ({"A": [[0, "1/x"], [0, 0]]}, r"A\[0\]\[1\]", "undefined constant"),
    ({"A": [[0, True], [0, 0]]}, r"A\[0\]\[1\]", "expected a number"),
    ({"colour": 1}, "spec", "unknown key"),
    ({"name": "has space"}, "name", "identifier"),
])
def test_bad_specs_name_the_field(over, field, pattern):
    with pytest.raises(SpecError, match=f"{field}.*{pattern}"):
        parse_spec(base_spec(**over))


def test_missing_key_and_bad_file(tmp_path):
    spec = base_spec()
    del spec["R"]
    with pytest.raises(SpecError, match="R: required key is missing"):
        parse_spec(spec)
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(SpecError, match="not valid TOML"):
        load_spec(bad)


def test_numbers_are_exact_rationals():
    m = load_spec(REPO / "models" / "quadrotor_10d.toml")
    import sympy as sp
    assert m.A[3, 7] == sp.Rational(981, 100)
    assert m.B[8, 1] == sp.Rational(125, 1000) / sp.Rational(3507, 1000000)


def test_degrees_match_the_feasibility_study():
    """Stationarity degrees after cancelling (README, "What is derived"): DI 4, quadrotor 8
    (fixed and PFF), 14 with the penalty."""
    di = derive(load_spec(REPO / "models" / "double_integrator_2d.toml"))
    quad = derive(load_spec(REPO / "models" / "quadrotor_10d.toml"))
    assert {k: f.degree for k, f in di.forms.items()} == {"fixed": 4, "pff": 4}
    assert {k: f.degree for k, f in quad.forms.items()} == {"fixed": 8, "pff": 8, "pffs": 14}


def test_identity_check_fails_loudly(monkeypatch):
    """Corrupting the Webb formula input must raise, proving the check is live."""
    import kinorrt.codegen.derive as d
    real = d._stationarity

    def broken(kind, nw, cost_num, cost_den, check_num):
        return real(kind, nw, cost_num, cost_den, d.scale(check_num, 2 * cost_den))
    monkeypatch.setattr(d, "_stationarity", broken)
    with pytest.raises(d.DerivationError, match="stationarity identity failed"):
        d.derive(load_spec(REPO / "models" / "double_integrator_2d.toml"))


FLOAT = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?"
                   r"|\d+[eE][-+]?\d+)(?![\w.])")          # not inside a word or a hash
ROUNDING = 1e-12      # relative to the literal's neighbourhood (WINDOW literals each side)
WINDOW = 16


def same_up_to_rounding(a: str, b: str) -> bool:
    """The texts are equal except for float literals that agree to ROUNDING times the
    largest magnitude among their WINDOW neighbours each side. The model-only tables of the
    non-nilpotent search come from expm / Cholesky / norm computations whose last bits depend
    on the OpenBLAS build and its threads (seen: numpy's wheel of 24 December 2026 against
    17 December's on the 6-state Clohessy-Wiltshire tables: 1e-17 of a row's scale, entries
    of 1e-9 that are rounding remainders next to 6e7 ones); the search's bounds carry margins
    far above that."""
    if a == b:
        return True
    if FLOAT.split(a) != FLOAT.split(b):
        return False
    x, y = (np.array(FLOAT.findall(t), float) for t in (a, b))
    if not (np.array_equal(np.isfinite(x), np.isfinite(y)) and np.all(x[~np.isfinite(x)] == y[~np.isfinite(y)])):
        return False
    m = np.maximum(np.abs(np.where(np.isfinite(x), x, 0)), np.abs(np.where(np.isfinite(y), y, 0)))
    scale = maximum_filter1d(m, 2 * WINDOW + 1, mode="nearest")
    d = np.abs(np.where(np.isfinite(x), x - y, 0.0))
    return bool(np.all(d <= ROUNDING * scale) and np.array_equal(x == 0, y == 0))


def _has_ktable(name):
    return load_spec(REPO / "models" / f"{name}.toml").ktable is not None


KTABLE = [n for n in BUNDLED if _has_ktable(n)]


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in KTABLE
                                  else n for n in BUNDLED])
def test_regeneration_reproduces_the_artifact(name):
    """Regenerating a bundled spec writes its committed artifact: byte for byte, or, where a
    BLAS build rounded differently, equal up to the last bits of its float literals
    (`same_up_to_rounding`) with the manifest's file hashes those of the texts written.
    Specs with [ktable] (minutes of mpmath per table) run under -m slow; the default run
    checks them with `test_regeneration_reproduces_the_artifact_sampled`."""
    _, files = generate_files(REPO / "models" / f"{name}.toml")
    folder = REPO / "generated" / name
    manifest = json.loads(files["manifest.json"])
    committed = json.loads((folder / "manifest.json").read_text())
    for fname, content in files.items():
        if fname == "manifest.json":
            continue
        if isinstance(content, bytes):              # the K(t) tables (.npz)
            old = (folder / fname).read_bytes()
            assert old == content or _same_tables(old, content), \
                f"{name}/{fname} differs: regenerate"
            assert committed["files"][fname] == hashlib.sha256(old).hexdigest()
            continue
        _check_text(name, fname, folder, content, committed)
    assert set(manifest["files"]) == set(committed["files"])
    _check_manifest_rest(name, manifest, committed)
    assert "/" not in manifest["regenerate"].split()[-1].rsplit("models/", 1)[0]
    assert str(REPO) not in files["manifest.json"]


@pytest.mark.parametrize("name", KTABLE)
def test_regeneration_reproduces_the_artifact_sampled(name):
    """The default run's regeneration check of a bundled spec with [ktable]: every file but
    the tables as in the full check; the tables' meta, edges and zmap exactly, and the cells
    `ktable.sample_cells` (the graded small-t end, the middle, the stiffest) rebuilt equal to
    the committed ones (as `_same_tables`), the committed bytes those the manifest hashes."""
    import io
    from kinorrt.codegen.ktable import ktable_sample
    model, files = generate_files(REPO / "models" / f"{name}.toml", ktables=False)
    folder = REPO / "generated" / name
    manifest = json.loads(files["manifest.json"])
    committed = json.loads((folder / "manifest.json").read_text())
    tables = sorted(f for f in committed["files"] if f.startswith("ktable_"))
    assert tables and set(manifest["files"]) == set(committed["files"]) - set(tables)
    for fname, content in files.items():
        if fname == "manifest.json":
            continue
        _check_text(name, fname, folder, content, committed)
    _check_manifest_rest(name, manifest, committed)
    kinds = [f[len("ktable_"):-len(".npz")] for f in tables]
    sample = ktable_sample(model, kinds)
    assert sorted(sample) == tables
    for fname, new in sample.items():
        raw = (folder / fname).read_bytes()
        assert committed["files"][fname] == hashlib.sha256(raw).hexdigest()
        old = np.load(io.BytesIO(raw))
        assert str(old["meta"]) == str(new["meta"])
        assert np.array_equal(old["edges"], new["edges"]) and \
            np.array_equal(old["zmap"], new["zmap"])
        for k, c in enumerate(new["cells"]):
            assert np.array_equal(old["scale"][c], new["scale"][k]), (fname, c)
            top = np.abs(old["coef"][c]).max()
            assert np.all(np.abs(old["coef"][c] - new["coef"][k]) <= 1e-12 * top), (fname, c)
            for key in ("delta", "weight"):
                assert np.allclose(old[key][c], new[key][k], rtol=1e-6, atol=0), (fname, c)


def _check_text(name, fname, folder, content, committed):
    """A regenerated text file equals the committed one (or up to rounding), whose bytes the
    committed manifest hashes."""
    old = (folder / fname).read_text()
    assert old == content or same_up_to_rounding(old, content), \
        f"{name}/{fname} differs: regenerate"
    assert committed["files"][fname] == hashlib.sha256(old.encode()).hexdigest()


def _check_manifest_rest(name, manifest, committed):
    """The regenerated manifest equals the committed one (up to rounding) outside `files`."""
    rest = {k: v for k, v in manifest.items() if k != "files"}
    rest_old = {k: v for k, v in committed.items() if k != "files"}
    assert same_up_to_rounding(json.dumps(rest_old, sort_keys=True),
                               json.dumps(rest, sort_keys=True)), f"{name}/manifest.json differs"


def _same_tables(a: bytes, b: bytes) -> bool:
    """Two K(t) table files equal up to a BLAS build's rounding of the fit: same arrays
    (names, shapes, meta, edges, zmap, scales exactly), coefficients to 1e-12 of each cell's
    largest, and delta to 1e-6 relative (the proof is redone on the rounded coefficients)."""
    import io
    x, y = np.load(io.BytesIO(a)), np.load(io.BytesIO(b))
    if set(x.files) != set(y.files) or str(x["meta"]) != str(y["meta"]):
        return False
    if any(not np.array_equal(x[k], y[k]) for k in ("edges", "zmap", "scale")):
        return False
    if x["coef"].shape != y["coef"].shape:
        return False
    top = np.abs(x["coef"]).max(axis=(1, 2, 3))[:, None, None, None]
    return bool(np.all(np.abs(x["coef"] - y["coef"]) <= 1e-12 * top)
                and np.allclose(x["delta"], y["delta"], rtol=1e-6, atol=0)
                and np.allclose(x["weight"], y["weight"], rtol=1e-6, atol=0))


def test_rounding_tolerance_is_not_a_loophole():
    """`same_up_to_rounding` accepts last-bit float changes only: a changed digit, a sign,
    a zero made nonzero, an extra term or a changed word is a difference."""
    a = "double t[3] = {1.1437211104999392, 0.0, -2.5e-07}; /* kr_probe */"
    assert same_up_to_rounding(a, a.replace("1.1437211104999392", "1.143721110499939"))
    for b in (a.replace("1.1437211104999392", "1.1437211105999392"),
              a.replace("-2.5e-07", "2.5e-07"), a.replace("0.0", "1e-300"),
              a.replace("};", ", 1.0};"), a.replace("kr_probe", "kr_probf"),
              a + " 33e58600a1", a.replace("0.0", "0.1")):
        assert not same_up_to_rounding(a, b), b


def test_altered_artifact_is_refused(tmp_path):
    from kinorrt.steering.model import Model
    model, folder = generate(REPO / "models" / "double_integrator_2d.toml", tmp_path / "di")
    Model(folder)  # loads
    c_file = folder / "double_integrator_2d.c"
    c_file.write_text(c_file.read_text() + "\n/* edit */\n")
    with pytest.raises(ArtifactError, match="altered.*kinorrt codegen"):
        Model(folder)


def test_serialized_fallback_matches_compiled():
    import kinorrt
    comp = kinorrt.load_model("quadrotor_10d")
    ser = kinorrt.load_model("quadrotor_10d", backend="serialized")
    rng = np.random.default_rng(3)
    x0, xt = rng.normal(size=(8, 10)), rng.normal(size=(8, 3))
    for kind in ("pff", "pffs"):
        a, b = comp.steer(kind, x0, xt), ser.steer(kind, x0, xt)
        assert np.allclose(a.cost, b.cost, rtol=1e-12) and np.allclose(a.xf, b.xf, rtol=1e-10)


def test_kinorrt_import_loads_no_sympy():
    code = ("import sys, kinorrt; m = kinorrt.load_model('double_integrator_2d'); "
            "m.steer('fixed', [0, 0, 0, 0], [1, 1, 0, 0]); "
            "import kinorrt.planners.core, kinorrt.problem.load, kinorrt.world.geometry; "
            "bad = [k for k in sys.modules if k.split('.')[0] in ('sympy', 'codegen')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_codegen_cli_bad_spec_exit_code(tmp_path):
    spec = tmp_path / "m.toml"
    spec.write_text('name = "x"\nstate = ["p"]\ninput = ["a"]\nA = [[0]]\nB = [[0]]\n'
                    'R = [[1]]\nsampled = ["p"]\nfree = []\n')
    proc = subprocess.run([sys.executable, "-m", "kinorrt.cli.main", "codegen", str(spec),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "not controllable" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()


def test_no_compiler_falls_back_to_serialized_with_one_warning(monkeypatch, tmp_path):
    from kinorrt.steering import artifacts
    from kinorrt.steering import model as steering
    monkeypatch.setattr(artifacts, "compiler", lambda: None)
    monkeypatch.setitem(steering._WARNED, "no_compiler", False)
    _, folder = generate(REPO / "models" / "double_integrator_2d.toml", tmp_path / "di")
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        m = steering.Model(folder)
    assert m.backend == "serialized"
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        steering.Model(folder)          # warned once only
    b = m.steer("fixed", [0, 0, 0, 0], [1, 1, 0, 0])
    assert b.cost[0] > b.tf[0] > 0


def test_build_failure_carries_compiler_stderr(tmp_path):
    from kinorrt.steering import artifacts
    from kinorrt.errors import BuildError
    bad = tmp_path / "broken.c"
    bad.write_text("int f( {\n")
    import os
    os.environ["KINORRT_CACHE"] = str(tmp_path / "cache")
    try:
        with pytest.raises(BuildError, match="compiling .*broken.c failed"):
            artifacts.build(bad, artifacts.compiler())
    finally:
        del os.environ["KINORRT_CACHE"]
