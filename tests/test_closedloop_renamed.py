"""A closed-loop scenario on the user's own machine: the regeneration scenario with the plant and the observers'
model written as model files whose every state, input and parameter is renamed gives the library run's
results (nothing in the loop, the observers or the summary is keyed on a symbol's name)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from driveobs.machines import get_machine
from driveobs.modelfile import model_to_toml
from driveobs.studies.closedloop import load_closed_loop, run_closed_loop
from driveobs.studies.scenario import find_scenario

RENAME = {
    "i_sa": "ia",
    "i_sb": "ib",
    "psi_ra": "phia",
    "psi_rb": "phib",
    "omega_e": "w",
    "T_r": "tr",
    "v_sa": "ua",
    "v_sb": "ub",
    "T_l": "tload",
    "R_s": "Rst",
    "R_r": "Rro",
    "L_s": "Lst",
    "L_r": "Lro",
    "M": "Lm",
    "J": "Jm",
    "f_v": "fric",
}
T_END = 3.6  # motoring, onto the line and the adaptive observers' losses on it
KEEP = ("adaptive-hinkkanen", "mras")


def _renamed(text: str) -> str:
    for old, new in RENAME.items():
        text = re.sub(rf"\b{old}\b", new, text)
    return text


def _user_scenario(tmp_path: Path) -> Path:
    (tmp_path / "plant.toml").write_text(
        _renamed(model_to_toml(get_machine("im_plant"))).replace('"im_plant"', '"mine"', 1)
    )
    (tmp_path / "obs.toml").write_text(
        _renamed(model_to_toml(get_machine("im"))).replace('name = "im"', 'name = "myim"', 1)
    )
    text = find_scenario("im-sensorless-regeneration").read_text()
    text = text.replace('model = "im_plant"', 'model_file = "plant.toml"').replace(
        'model = "im"', 'model_file = "obs.toml"'
    )
    text = text.replace('input = "T_l"', 'input = "tload"').replace("R_s = 2.576e-3", "Rst = 2.576e-3")
    text = re.sub(r"x0 = \{[^}]*\}", "x0 = { ia = 0.0, ib = 0.0, phia = 0.0, phib = 0.0, w = 0.0, tr = 0.0 }", text)
    path = tmp_path / "mine.toml"
    path.write_text(text)
    return path


def _observers(sc):  # type: ignore[no-untyped-def]
    import dataclasses

    return dataclasses.replace(sc, observers=tuple(o for o in sc.observers if o.label in KEEP)).shortened(T_END)


def test_a_renamed_machine_gives_the_library_closed_loop(tmp_path: Path) -> None:
    user = _observers(load_closed_loop(_user_scenario(tmp_path)))
    assert user.plant.state_names[0] == "ia" and all(o.model.name == "myim" for o in user.observers)
    library = _observers(load_closed_loop("im-sensorless-regeneration"))
    a = run_closed_loop(user, progress=False).summary
    b = run_closed_loop(library, progress=False).summary
    assert set(a.runs) == set(b.runs) == {"sensored", *KEEP}
    for label in a.runs:
        ra, rb = a.runs[label], b.runs[label]
        assert ra.lost_control == rb.lost_control
        assert (
            ra.lost_control_at == pytest.approx(rb.lost_control_at)
            if rb.lost_control_at
            else ra.lost_control_at is None
        )
        for w in rb.windows:
            assert ra.windows[w].speed_error_rms == pytest.approx(rb.windows[w].speed_error_rms, rel=1e-9, abs=1e-9)
            assert ra.windows[w].angle_error_max == pytest.approx(rb.windows[w].angle_error_max, rel=1e-9, abs=1e-12)
    assert a.runs["adaptive-hinkkanen"].lost_control  # the physics survives the renaming: lost on the line
