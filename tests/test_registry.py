"""The controller registry: names in suite order, lazy entries that resolve, name and policy-file checks."""

from __future__ import annotations

import pytest

from hybrid_cola import registry


def test_names_in_the_order_the_suites_run_them():
    ablations = ("student-transformer", "student-h10", "student-h50", "student-leader-h10", "student-leader-h50", "cola",
                 "cola-leader", "goal-estimation", "vanilla-mlp")
    assert registry.CONTROLLERS == ("wbc", "locomotion", "admittance", "admittance-ft", "admittance-leader", "teacher",
                                    "student", "student-leader", "teacher-leader", *ablations)
    assert [c for c in registry.CONTROLLERS if registry.is_learned(c)] == ["teacher", "student", "student-leader",
                                                                           "teacher-leader", *ablations]


def test_the_learned_entries_are_the_learned_controllers_table():
    from hybrid_cola.learning.learned_controllers import LEARNED

    assert [c for c in registry.CONTROLLERS if registry.is_learned(c)] == list(LEARNED)


def test_the_core_set_is_the_baselines_and_the_shipped_policies():
    assert registry.CORE_CONTROLLERS == ("wbc", "locomotion", "admittance", "admittance-ft", "teacher", "student",
                                         "student-leader", "teacher-leader")


def test_collab_test_defaults_to_every_buildable_controller_the_others_to_the_core(monkeypatch):
    from hybrid_cola.bench.suites import SuiteSpec

    monkeypatch.setattr(registry, "available_controllers", lambda: ("wbc", "admittance", "student-h10", "cola"))
    assert SuiteSpec("collab").controllers == ("wbc", "admittance")
    assert SuiteSpec("heldout").controllers == ("wbc", "admittance")
    assert SuiteSpec("collab-test").controllers == ("wbc", "admittance", "student-h10", "cola")


def test_every_entry_resolves_to_a_callable():
    for name, entry in registry.REGISTRY.items():
        assert callable(entry.load()), name


def test_check_controller_names_the_choices_and_refuses_a_policy_for_a_rule_based_one():
    registry.check_controller("student", "p.pt")
    with pytest.raises(ValueError, match="unknown controller 'mpc'; choose from wbc, locomotion, admittance"):
        registry.check_controller("mpc")
    with pytest.raises(ValueError, match="controller 'admittance' runs no policy: a policy file is for teacher, student"):
        registry.check_controller("admittance", "p.pt")


def test_make_controller_builds_the_named_one():
    wbc = registry.make_controller("wbc")
    assert wbc.name == "wbc" and wbc.needs_wrist_ft and not wbc.needs_privileged
    assert registry.make_controller("admittance-ft").name == "admittance-ft"
