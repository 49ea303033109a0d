"""What a network keeps with a namespace of its settings (``Namespace.memo``): each answer
is the one worked out afresh for those settings, whatever was asked before."""

from __future__ import annotations

from beac.api.stream import parameter_texts, quantity_text
from beac.engine.compile import POT_VALUES_KEPT, compile_patch, parse_assignments
from beac.engine.machine import Machine


def test_pot_values_are_those_of_the_settings_asked_for() -> None:
    m = Machine("pescara")
    net = m.net
    asked = [parse_assignments(a, net) for a in (
        {"fuel_energy": 36000}, {"fuel_energy": 48000},
        {"fuel_energy": 48000, "P14.1": 0.5}, {"fuel_energy": 36000})]
    got = [net.pot_values(s) for s in asked]
    fresh = compile_patch(m.patch)     # nothing kept; a namespace given: worked out anew
    want = [fresh.pot_values(s, fresh.namespace(s)) for s in asked]
    assert got == want
    assert got[2]["P14.1"] == 0.5 != got[1]["P14.1"]
    got[0]["P14.1"] = 0.0               # a caller's copy: what is kept stays as it was
    assert net.pot_values(asked[0]) == want[0]


def test_parameter_texts_follow_the_machine_s_settings() -> None:
    m = Machine("pescara")
    before = parameter_texts(m)
    m.assign({"fuel_energy": 40000, "P_b0": 290})
    after = parameter_texts(m)
    ns = compile_patch(m.patch).namespace(m.settings)
    assert after == {k: quantity_text(ns[k]) for k in m.patch.parameters}
    assert after["fuel_energy"] != before["fuel_energy"]


def test_a_knob_turned_through_many_values_keeps_a_few_answers() -> None:
    """Pot overrides are not in a namespace's key: the answers kept for them are the last
    POT_VALUES_KEPT, each still the settings' own."""
    m = Machine("pescara")
    net = m.net
    for k in range(5 * POT_VALUES_KEPT):
        s = parse_assignments({"P14.1": k / (5 * POT_VALUES_KEPT)}, net)
        assert net.pot_values(s)["P14.1"] == k / (5 * POT_VALUES_KEPT)
    assert len(net.namespace(s).memo["pot_values"]) == POT_VALUES_KEPT
