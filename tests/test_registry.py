"""How a run names its controller (``sim.registry``): a class, factory or object given in
Python, an installed entry point, ``module:attr``, and the errors that name what is wrong."""

from importlib.metadata import EntryPoint

import numpy as np
import pytest
from pydantic import BaseModel

from maglev.sim import registry
from maglev.sim.builtin import PIVParams, piv
from maglev.sim.errors import ConfigError

SHORT = {"duration_s": 1.0}


def test_a_class_defined_in_a_test_runs_as_the_law_it_wraps(maglev_scenario):
    """A class that cannot be imported (defined in a function) is kept in this process; the
    run it gives is the built-in PIV's to the bit, since it computes the same commands."""

    class LocalPIV:
        def __init__(self, params, plant):
            self._piv = piv(PIVParams(), plant)
            self.dt = plant.dt

        def reset(self, initial_gap_m=None):
            self._piv.reset(initial_gap_m)

        def step(self, t_s, ref_m, gap_meas_m):
            return self._piv.step(t_s, ref_m, gap_meas_m)

    ref = registry.as_ref(LocalPIV)
    assert "<locals>" in ref and registry.resolve(ref).factory is LocalPIV
    local = maglev_scenario("servo", controller=LocalPIV, **SHORT)
    builtin = maglev_scenario("servo", controller="piv", **SHORT)
    assert local.status == builtin.status == "ok"
    np.testing.assert_array_equal(local.trace["gap_m"], builtin.trace["gap_m"])


def test_an_importable_class_is_named_by_module_and_attribute():
    """So that worker processes can import it: nothing is kept in the process."""
    from controllers_for_tests import FullCurrent

    ref = registry.as_ref(FullCurrent)
    assert ref == "controllers_for_tests:FullCurrent"
    assert ref not in registry._LOCAL
    assert registry.resolve(ref).label == "3 A"  # the class's own label


def test_a_ready_object_is_the_very_object_the_run_steps(maglev_scenario):
    class Constant:
        """Commands no current (the ball stays on the post) and counts its steps."""

        label = "counted"
        dt = 1e-3

        def __init__(self):
            self.steps = 0

        def reset(self, initial_gap_m=None):
            self.steps = 0

        def step(self, t_s, ref_m, gap_meas_m):
            self.steps += 1
            return 0.0  # no current: the ball stays on the post

    controller = Constant()
    outcome = maglev_scenario("servo", controller=controller, **SHORT)
    assert outcome.runs[0].label == "counted"
    assert controller.steps == len(outcome.trace["gap_m"]) == round(SHORT["duration_s"] / controller.dt)


def test_an_object_named_like_a_builtin_does_not_shadow_it():
    class Named:
        label, dt = "piv", 1e-3

        def reset(self, initial_gap_m=None):
            pass

        def step(self, t_s, ref_m, gap_meas_m):
            return 0.0

    assert registry.register_instance(Named()) == "user:piv"
    assert registry.resolve("piv").factory is not registry.resolve("user:piv").factory


def test_an_installed_entry_point_is_a_name(monkeypatch):
    """A user's package adds ``name = module:attr`` to the ``maglev.controllers`` group; a
    built-in's name cannot be taken that way."""
    points = [
        EntryPoint("full", "controllers_for_tests:FullCurrent", registry.ENTRY_POINT_GROUP),
        EntryPoint("piv", "controllers_for_tests:FullCurrent", registry.ENTRY_POINT_GROUP),
    ]
    monkeypatch.setattr(registry, "entry_points", lambda group: [p for p in points if p.group == group])
    registry.installed.cache_clear()
    registry._resolve_cached.cache_clear()
    try:
        assert registry.installed() == {"full": "controllers_for_tests:FullCurrent"}
        assert "full" in registry.names() and registry.names()["piv"] == registry.BUILTIN["piv"][1]
        assert registry.resolve("full").factory.__name__ == "FullCurrent"
        assert registry.resolve("piv").label == "PIV"
    finally:
        registry.installed.cache_clear()
        registry._resolve_cached.cache_clear()


class NotPydantic:
    pass


def factory_with_plain_params(params, plant):
    raise AssertionError("never built")


factory_with_plain_params.Params = NotPydantic  # type: ignore[attr-defined]


class NoStep:
    def __init__(self, params, plant):
        pass


def no_arguments():
    raise AssertionError("never called")


@pytest.mark.parametrize(
    "obj, says",
    [
        (3, "must name a class or a factory of (params, plant)"),
        (factory_with_plain_params, "its Params must be a pydantic model"),
        (NoStep, "has no step() and reset()"),
        (no_arguments, "must be called as factory(params, plant)"),
    ],
)
def test_what_is_no_controller_is_refused_with_the_reason(obj, says):
    with pytest.raises(ConfigError, match="^controller = ") as error:
        registry.spec_of(obj, "mine")
    assert says in str(error.value)


@pytest.mark.parametrize(
    "ref, says",
    [
        ("no_such_module:Thing", "cannot import 'no_such_module:Thing'"),
        ("controllers_for_tests:NoSuchThing", "cannot import 'controllers_for_tests:NoSuchThing'"),
        ("pid", "must be one of eimc, piv, imc, lqr"),
        (42, "must be a name or module:attr"),
    ],
)
def test_a_name_that_names_nothing_is_refused_with_what_is_allowed(ref, says):
    with pytest.raises(ConfigError) as error:
        registry.resolve(ref)
    assert says in str(error.value)


def test_a_builtin_without_a_signature_is_taken_on_trust():
    """``_check_factory`` cannot read a builtin's signature; the spec is made all the same."""
    assert registry.spec_of(min, "min").params is registry.NoParams


def test_controller_parameters_are_checked_by_the_controllers_own_schema():
    """Even a schema with pydantic's default config (which ignores unknown keys) refuses a
    mistyped key: it would otherwise be dropped without a word."""

    class Params(BaseModel):
        gain: float = 1.0

    def factory(params, plant):
        raise AssertionError("never built")

    factory.Params = Params  # type: ignore[attr-defined]
    spec = registry.spec_of(factory, "mine")
    assert spec.validate_params({"gain": 2.0}).gain == 2.0
    with pytest.raises(ConfigError, match=r"controller\.gian.*not a parameter of mine.*controller\.gain"):
        spec.validate_params({"gian": 2.0})


def test_objects_and_local_classes_are_kept_by_identity_not_by_name():
    """Two objects of one label are two controllers (the second ``LABEL#2``, labelled
    ``LABEL #2``); the same object twice is one; two local classes of one name are two."""

    class Same:
        label, dt = "same-label", 1e-3

        def reset(self, initial_gap_m=None):
            pass

        def step(self, t_s, ref_m, gap_meas_m):
            return 0.0

    first, second = Same(), Same()
    refs = registry.as_ref(first), registry.as_ref(second)
    assert refs[0] != refs[1] and registry.as_ref(first) == refs[0]
    assert registry.resolve(refs[1]).label == registry.resolve(refs[0]).label + " #2"
    assert registry.resolve(refs[0]).factory(None, None) is first
    assert registry.resolve(refs[1]).factory(None, None) is second

    def make():
        class Local:
            def __init__(self, params, plant):
                self.dt = plant.dt

            def reset(self, initial_gap_m=None):
                pass

            def step(self, t_s, ref_m, gap_meas_m):
                return 0.0

        return Local

    one, other = make(), make()
    assert registry.as_ref(one) != registry.as_ref(other)
    assert registry.resolve(registry.as_ref(other)).factory is other


def test_a_controller_whose_period_is_nan_is_refused():
    from maglev.sim.build import check_controller

    class NaNPeriod:
        dt = float("nan")

        def reset(self, initial_gap_m=None):
            pass

        def step(self, t_s, ref_m, gap_meas_m):
            return 0.0

    with pytest.raises(ConfigError, match="nan"):
        check_controller(NaNPeriod(), 1e-3, "nan-period")


def test_a_users_module_in_the_working_directory_is_found_last(tmp_path, monkeypatch):
    """``maglev run --controller mine:Law`` from the folder holding ``mine.py`` finds it, as
    ``python -m maglev`` would, from the console script too (whose ``sys.path`` lacks the
    working directory); the directory is searched after every installed module, so a file there
    named like one (``json.py``) never shadows it."""
    import json
    import sys

    from maglev.sim.registry import import_users_module

    (tmp_path / "mine_cwd_law.py").write_text("LAW = 42\n")
    (tmp_path / "json.py").write_text("raise RuntimeError('shadowed')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    monkeypatch.delitem(sys.modules, "mine_cwd_law", raising=False)
    assert import_users_module("mine_cwd_law").LAW == 42
    assert sys.path[-1] == str(tmp_path)
    assert import_users_module("json") is json
    with pytest.raises(ModuleNotFoundError):
        import_users_module("no_such_module_anywhere_xyz")
