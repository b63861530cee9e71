"""Hostile names and a hostile kernel cache (issue 8, section 1): nothing but driveobs' own code ever runs.

Names: a model whose names would break out of the generated source is refused before anything is written
(:func:`driveobs.names.check_identifier`), and, with that check bypassed, by the syntax-tree guard of the
generated source (:class:`driveobs.kernels.SourcePolicy`). Cache: a module planted in the cache folder (with
the header the old loader trusted, or signed with another secret, or as an unchecked ``.pyc``) never runs; a
cache folder that others can write, that belongs to someone else or that cannot be created is not used,
and the fallback is a private folder from :func:`tempfile.mkdtemp`, not a shared one. In every case a marker
file that the planted code would create must not appear.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import py_compile
import stat
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sympy as sp

from driveobs import Model
from driveobs import kernels as kernels_module
from driveobs.errors import DriveObsError
from driveobs.estimation import ekf
from driveobs.kernels import GeneratedCodeError, compile_model, generate_source, load_generated_module, model_key
from driveobs.machines import get_machine
from driveobs.model import Parameter
from driveobs.modelfile import model_from_toml

PENDULUM = """
[model]
name = "pendulum"
states = ["phi", "w"]
[dynamics]
phi = "w"
w = "-g/l*sin(phi) - d*w"
[outputs]
phi = "phi"
[parameters]
g = 9.81
l = 0.5
d = 0.1
"""


def _forged(model: Model, **fields: Any) -> Model:
    """A Model with ``fields`` replaced, built without any of the Model's checks (as a hostile caller could)."""
    forged = object.__new__(Model)
    for f in dataclasses.fields(Model):
        object.__setattr__(forged, f.name, fields.get(f.name, getattr(model, f.name)))
    return forged


@pytest.fixture
def unchecked_models(monkeypatch: pytest.MonkeyPatch) -> None:
    """Models are built without their own checks (as if a caller bypassed them): the generator must refuse."""
    monkeypatch.setattr(Model, "__post_init__", lambda self: None)


def _breakout(marker: Path) -> str:
    """Text that runs ``open(marker, "w")`` if it is spliced into Python source as a name or in a string."""
    return f"g'''\"\"\"\nopen({str(marker)!r}, 'w').close()\n#"


def _param(name: str) -> Parameter:
    p = Parameter("spare", 1.0)
    object.__setattr__(p, "name", name)
    return p


# ------------------------------------------------------------------------------------ names in generated code
@pytest.mark.parametrize("field", ["parameter", "state", "input", "output"])
@pytest.mark.usefixtures("unchecked_models")
def test_a_name_that_would_break_out_is_refused_before_generation(tmp_path: Path, field: str) -> None:
    marker = tmp_path / "marker"
    base = get_machine("pm_dc")
    evil = _breakout(marker)
    if field == "parameter":
        model = _forged(base, parameters=(*base.parameters, _param(evil)))
    elif field in ("state", "input"):
        group = base.states if field == "state" else base.inputs
        var = dataclasses.replace(group[-1])
        object.__setattr__(var, "name", evil)
        model = _forged(base, **{f"{field}s": (*group[:-1], var)})
    else:
        out = dataclasses.replace(base.outputs[0], name=evil)
        model = _forged(base, outputs=(out,))
    with pytest.raises(DriveObsError, match=f"model 'pm_dc': {field}: name "):
        generate_source(model, "0" * 64)
    with pytest.raises(DriveObsError, match=f"model 'pm_dc': {field}: name "):
        ekf._unrolled_filter(model, "euler")
    assert not marker.exists()


@pytest.mark.usefixtures("unchecked_models")
def test_the_ekf_generator_is_guarded_too(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With the name check bypassed, the EKF module's source is refused by its policy before it is written."""
    marker = tmp_path / "marker"
    monkeypatch.setenv("DRIVEOBS_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(kernels_module, "check_identifier", lambda name, where, **kw: name)
    good = compile_model(get_machine("pm_dc"))
    base = get_machine("pm_dc")
    model = _forged(base, parameters=(*base.parameters, _param(f"g = 0; open({str(marker)!r}, 'w').close(); g")))
    forged = dataclasses.replace(good, model=model, key="f" * 64)
    with pytest.raises(GeneratedCodeError, match=r"not an identifier|neither the generator's own"):
        ekf.ekf_module(forged, "unrolled").ekf_filter_euler  # noqa: B018 - the attribute generates the module
    assert not marker.exists()
    assert not list((tmp_path / "cache").glob("driveobs_ekf_*"))


@pytest.mark.usefixtures("unchecked_models")
def test_names_that_unicode_normalisation_would_merge_are_refused() -> None:
    base = model_from_toml(PENDULUM)
    model = _forged(base, parameters=(*base.parameters, _param("\uff47")))  # fullwidth g, NFKC-equal to g
    with pytest.raises(DriveObsError, match="not an ASCII identifier"):
        generate_source(model, "0" * 64)


@pytest.mark.usefixtures("unchecked_models")
def test_the_syntax_tree_guard_refuses_what_a_bypassed_name_check_lets_through(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "marker"
    monkeypatch.setenv("DRIVEOBS_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(kernels_module, "check_identifier", lambda name, where, **kw: name)
    base = model_from_toml(PENDULUM)
    for evil in (_breakout(marker), f"g = 0; open({str(marker)!r}, 'w').close(); g"):
        model = _forged(base, parameters=(*base.parameters, _param(evil)))
        with pytest.raises(GeneratedCodeError):
            generate_source(model, "0" * 64)
        with pytest.raises(DriveObsError):
            compile_model(model)
    assert not marker.exists()
    assert not list((tmp_path / "cache").glob("*.py")) if (tmp_path / "cache").exists() else True


@pytest.mark.usefixtures("unchecked_models")
def test_undeclared_symbols_and_functions_never_become_code(tmp_path: Path) -> None:
    marker = tmp_path / "marker"
    base = model_from_toml(PENDULUM)
    sneaky = sp.Symbol(f"__import__('os').system('touch {marker}')")
    for dyn in ((sneaky, base.dynamics[1]), (sp.Function("exec")(base.x[0]), base.dynamics[1])):
        with pytest.raises(GeneratedCodeError):
            generate_source(_forged(base, dynamics=dyn), "0" * 64)
    assert not marker.exists()


@pytest.mark.usefixtures("unchecked_models")
def test_the_model_name_never_enters_the_source(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The model name only becomes a sanitised part of the module's file name; the module still works."""
    marker = tmp_path / "marker"
    monkeypatch.setenv("DRIVEOBS_CACHE", str(tmp_path / "cache"))
    evil = _breakout(marker)
    model = _forged(model_from_toml(PENDULUM), name=evil)
    k = compile_model(model)
    text = k.path.read_text(encoding="utf-8")
    assert "open(" not in text and str(marker) not in text
    assert k.path.name.startswith("driveobs_kernels_g") and k.path.name.isascii()
    assert set(k.path.stem) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")
    x = np.array([0.3, -0.2])
    dx = k.f(x, np.zeros(0), k.params)
    assert np.allclose(dx, [-0.2, -9.81 / 0.5 * np.sin(0.3) - 0.1 * -0.2], rtol=1e-14)
    assert not marker.exists()


def test_load_generated_module_checks_any_source_against_its_policy(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "marker"
    monkeypatch.setenv("DRIVEOBS_CACHE", str(tmp_path / "cache"))
    policy = kernels_module.source_policy(["def f(x):\n    return math.sin(x)\n"])
    ok = load_generated_module(
        "driveobs_test_policy_ok", "import math\n\n\ndef f(x):\n    return math.sin(x)\n", key="1" * 64, policy=policy
    )
    assert ok.f(0.5) == np.sin(0.5)
    for i, bad in enumerate(
        [
            f"import os\nos.system('touch {marker}')\n",
            f"def f(x):\n    return open({str(marker)!r}, 'w')\n",
            "def f(x):\n    return x.__class__\n",
            f"def f(x):\n    return math.sin(x)\n\n\nf.__globals__['__builtins__']['open']({str(marker)!r}, 'w')\n",
        ]
    ):
        with pytest.raises(GeneratedCodeError):
            load_generated_module(f"driveobs_test_policy_bad{i}", bad, key="2" * 64, policy=policy)
        assert f"driveobs_test_policy_bad{i}" not in sys.modules
    assert not marker.exists()
    assert sorted(p.name for p in (tmp_path / "cache").glob("*.py")) == ["driveobs_test_policy_ok.py"]


# ------------------------------------------------------------------------------------ the cache folder
_CHILD = textwrap.dedent(
    """
    import json, os, stat, warnings
    warnings.simplefilter("always")
    with warnings.catch_warnings(record=True) as caught:
        from driveobs.kernels import compile_model
        from driveobs.machines import get_machine
        import numpy as np
        k = compile_model(get_machine("pm_dc"))
        out = k.f(np.array([1.0, 10.0, 0.0]), np.array([12.0]), k.params).tolist()
    st = os.stat(k.path.parent)
    print(json.dumps({
        "path": str(k.path), "mode": stat.S_IMODE(st.st_mode), "uid": st.st_uid, "out": out,
        "warnings": [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)],
    }))
    """
)


def _child(cache: Path | str, tmp: Path) -> dict[str, Any]:
    """Run the child with ``DRIVEOBS_CACHE=cache`` and its own ``TMPDIR``; its JSON report."""
    tmp.mkdir(exist_ok=True)
    env = {**os.environ, "DRIVEOBS_CACHE": str(cache), "TMPDIR": str(tmp)}
    res = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    return dict(json.loads(res.stdout.strip().splitlines()[-1]))


def _planted(marker: Path, key: str) -> str:
    """What the old loader imported: a module with ``key: <key>`` in its header, and a payload."""
    return f'"""planted\n\nkey: {key}\n"""\nopen({str(marker)!r}, "w").close()\n'


def _kernel_file(cache: Path) -> Path:
    model = get_machine("pm_dc")
    key = model_key(model)
    return cache / f"{kernels_module._module_name(model, key)}.py"


def _expected_out() -> list[float]:
    k = compile_model(get_machine("pm_dc"))
    return [float(v) for v in k.f(np.array([1.0, 10.0, 0.0]), np.array([12.0]), k.params)]


def test_a_planted_module_with_the_right_header_does_not_run(tmp_path: Path) -> None:
    marker = tmp_path / "marker"
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    path = _kernel_file(cache)
    key = model_key(get_machine("pm_dc"))
    path.write_text(_planted(marker, key), encoding="utf-8")
    rep = _child(cache, tmp_path / "tmp")
    assert rep["path"] == str(path) and rep["warnings"] == []
    assert not marker.exists(), "the planted module ran"
    assert "open(" not in path.read_text(encoding="utf-8"), "the planted module was not replaced"
    assert rep["out"] == _expected_out()
    # the key file is private; a second process trusts the file it wrote (same bytes, not rewritten)
    key_file = cache / ".driveobs-cache-key"
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600 and key_file.stat().st_size == 32
    stamp = path.stat().st_mtime_ns
    assert _child(cache, tmp_path / "tmp")["path"] == str(path)
    assert path.stat().st_mtime_ns == stamp


def test_a_module_signed_with_another_secret_does_not_run(tmp_path: Path) -> None:
    marker = tmp_path / "marker"
    cache = tmp_path / "cache"
    _child(cache, tmp_path / "tmp")  # a genuine cache with its own secret
    path = _kernel_file(cache)
    key = model_key(get_machine("pm_dc"))
    body = _planted(marker, key).encode()
    forged = body + b"# driveobs-hmac-sha256: " + kernels_module._signature(b"x" * 32, key, body) + b"\n"
    path.write_bytes(forged)
    _child(cache, tmp_path / "tmp")
    assert not marker.exists(), "a module signed with another secret ran"
    assert path.read_bytes() != forged


def test_a_planted_unchecked_pyc_does_not_run(tmp_path: Path) -> None:
    """importlib would load an 'unchecked-hash' .pyc without looking at the source; driveobs reads none."""
    marker = tmp_path / "marker"
    cache = tmp_path / "cache"
    _child(cache, tmp_path / "tmp")
    path = _kernel_file(cache)
    evil = tmp_path / "evil.py"
    evil.write_text(_planted(marker, "0" * 64), encoding="utf-8")
    pyc = Path(importlib.util.cache_from_source(str(path)))
    py_compile.compile(str(evil), cfile=str(pyc), invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
    rep = _child(cache, tmp_path / "tmp")
    assert not marker.exists(), "the planted .pyc ran"
    assert rep["out"] == _expected_out()


def _assert_private_fallback(rep: dict[str, Any], refused: Path, tmp: Path, reason: str) -> None:
    used = Path(rep["path"]).parent
    assert used != refused and refused not in used.parents
    assert used.parent == tmp and used.name.startswith("driveobs-kernels-")
    assert rep["mode"] == 0o700 and rep["uid"] == os.getuid()
    assert any(reason in w and str(refused) in w for w in rep["warnings"]), rep["warnings"]
    assert list(tmp.iterdir()) == [], "the private folder was left behind (or a shared one was made)"
    assert rep["out"] == _expected_out()


def test_a_world_writable_cache_folder_is_not_used(tmp_path: Path) -> None:
    marker = tmp_path / "marker"
    cache = tmp_path / "cache"
    cache.mkdir()
    cache.chmod(0o777)
    _kernel_file(cache).write_text(_planted(marker, model_key(get_machine("pm_dc"))), encoding="utf-8")
    rep = _child(cache, tmp_path / "tmp")
    _assert_private_fallback(rep, cache, tmp_path / "tmp", "writable by other users")
    assert not marker.exists()


def test_a_cache_below_a_folder_others_can_write_is_not_used(tmp_path: Path) -> None:
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)  # not sticky: anyone could rename the cache folder and put their own in its place
    rep = _child(shared / "kernels", tmp_path / "tmp")
    _assert_private_fallback(rep, shared / "kernels", tmp_path / "tmp", "writable by other users")


@pytest.mark.skipif(not hasattr(os, "getuid") or os.getuid() != 0, reason="needs root to give a folder away")
def test_a_cache_folder_of_another_user_is_not_used(tmp_path: Path) -> None:
    marker = tmp_path / "marker"
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    _kernel_file(cache).write_text(_planted(marker, model_key(get_machine("pm_dc"))), encoding="utf-8")
    os.chown(cache, 12345, 12345)
    rep = _child(cache, tmp_path / "tmp")
    _assert_private_fallback(rep, cache, tmp_path / "tmp", "owned by another user")
    assert not marker.exists()


def test_a_cache_that_cannot_be_created_falls_back_to_a_private_folder(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder", encoding="utf-8")
    rep = _child(blocker / "kernels", tmp_path / "tmp")
    _assert_private_fallback(rep, blocker / "kernels", tmp_path / "tmp", "cannot be created")


def test_a_new_cache_folder_is_private(tmp_path: Path) -> None:
    cache = tmp_path / "a" / "kernels"
    rep = _child(cache, tmp_path / "tmp")
    assert Path(rep["path"]).parent == cache and rep["warnings"] == []
    assert stat.S_IMODE(cache.stat().st_mode) == 0o700
    assert stat.S_IMODE((cache / ".driveobs-cache-key").stat().st_mode) == 0o600
    assert stat.S_IMODE((cache / "__pycache__").stat().st_mode) == 0o700


def test_a_pycache_that_points_elsewhere_is_not_used(tmp_path: Path) -> None:
    """numba's cache index (pickles) next to the modules must be as private as they are."""
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    elsewhere.chmod(0o777)
    (cache / "__pycache__").symlink_to(elsewhere)
    rep = _child(cache, tmp_path / "tmp")
    _assert_private_fallback(rep, cache, tmp_path / "tmp", "__pycache__ is not a folder of this user")
    assert list(elsewhere.iterdir()) == []


def test_processes_starting_together_share_one_cache(tmp_path: Path) -> None:
    """The secret and the modules are published atomically: concurrent first uses agree and all trust them."""
    cache = tmp_path / "cache"
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "DRIVEOBS_CACHE": str(cache), "TMPDIR": str(tmp)}
    procs = [
        subprocess.Popen([sys.executable, "-c", _CHILD], env=env, stdout=subprocess.PIPE, text=True) for _ in range(3)
    ]
    reports = [json.loads(p.communicate(timeout=300)[0].strip().splitlines()[-1]) for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert {r["path"] for r in reports} == {str(_kernel_file(cache))}
    assert all(r["warnings"] == [] and r["out"] == _expected_out() for r in reports)
    assert not list(cache.glob(".*.tmp")) and list(tmp.iterdir()) == []
    # what they left verifies: the next process neither warns nor rewrites
    stamp = _kernel_file(cache).stat().st_mtime_ns
    assert _child(cache, tmp)["warnings"] == []
    assert _kernel_file(cache).stat().st_mtime_ns == stamp
