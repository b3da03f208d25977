"""The scenario generator: an accept filter redraws refused scenarios, deterministically."""


def test_generator_redraws_scenarios_the_filter_refuses():
    from us_sim_bridge.scenario import generate_scenarios

    plain = generate_scenarios(6, 4)
    refused = {plain[1].name: plain[1]}
    kept = generate_scenarios(6, 4, accept=lambda s: s != refused.get(s.name))
    assert kept[0] == plain[0]
    assert kept[1] != plain[1] and kept[1].name == plain[1].name
    assert generate_scenarios(6, 4, accept=lambda s: s != refused.get(s.name)) == kept
