"""Tests of vessel_formation.graph: weights, neighbours, topics and validation."""
from __future__ import annotations

import pytest

from vessel_formation.errors import ConfigError
from vessel_formation.graph import CommGraph, graph_from_config
from vessel_formation.wire.names import CONTROL_WRENCH, ODOM
from vessel_formation.wire.names import topic as vessel_topic

VESSELS = ('vessel_1', 'vessel_2', 'vessel_3')
PAPER = {'leader': 'vessel_1',
         'neighbours': {'vessel_2': {'vessel_1': 1.0, 'vessel_3': 1.0},
                        'vessel_3': {'vessel_1': 1.0, 'vessel_2': 1.0}}}


def test_paper_graph_neighbours_and_weights() -> None:
    g = graph_from_config(PAPER, VESSELS)
    assert isinstance(g, CommGraph)
    assert g.vessels == VESSELS and g.leader == 'vessel_1'
    assert g.neighbours('vessel_1') == {}
    assert g.neighbours('vessel_2') == {'vessel_1': 1.0, 'vessel_3': 1.0}
    assert g.neighbours('vessel_3') == {'vessel_1': 1.0, 'vessel_2': 1.0}
    assert g.reference_gain('vessel_1') == 1.0
    assert g.reference_gain('vessel_2') == 0.0 == g.reference_gain('vessel_3')


def test_weights_are_kept_and_converted_to_float() -> None:
    g = graph_from_config({'leader': 'vessel_1',
                           'neighbours': {'vessel_2': {'vessel_1': 2},
                                          'vessel_3': {'vessel_2': 0.5, 'vessel_1': 3}}},
                          VESSELS)
    assert g.neighbours('vessel_2') == {'vessel_1': 2.0}
    w3 = g.neighbours('vessel_3')
    assert list(w3) == ['vessel_2', 'vessel_1']      # insertion order is kept
    assert all(isinstance(w, float) for w in w3.values())
    # neighbours() returns a copy: editing it does not change the graph
    w3['vessel_2'] = 99.0
    assert g.neighbours('vessel_3')['vessel_2'] == 0.5


def test_chain_reaches_every_follower() -> None:
    """vessel_3 only hears vessel_2, which hears the leader: a valid directed chain."""
    g = graph_from_config({'leader': 'vessel_1',
                           'neighbours': {'vessel_2': {'vessel_1': 1.0},
                                          'vessel_3': {'vessel_2': 1.0}}}, VESSELS)
    assert g.neighbours('vessel_3') == {'vessel_2': 1.0}


def test_odom_topics_follow_the_graph() -> None:
    g = graph_from_config(PAPER, VESSELS)
    assert g.odom_topics('vessel_1') == []
    assert g.odom_topics('vessel_2') == ['/vessel_1/odom', '/vessel_3/odom']
    assert g.odom_topics('vessel_3') == ['/vessel_1/odom', '/vessel_2/odom']
    assert vessel_topic('vessel_2', ODOM) == '/vessel_2/odom'
    assert vessel_topic('vessel_2', CONTROL_WRENCH) == '/vessel_2/control_wrench'


def test_to_config_round_trips() -> None:
    g = graph_from_config(PAPER, VESSELS)
    assert g.to_config() == PAPER
    assert graph_from_config(g.to_config(), VESSELS) == g


@pytest.mark.parametrize('neighbours, field, value', [
    ({'vessel_2': {'vessel_1': 1.0}, 'vessel_9': {'vessel_1': 1.0},
      'vessel_3': {'vessel_1': 1.0}}, 'graph.neighbours.vessel_9', 'vessel_9'),
    ({'vessel_2': {'vessel_1': 1.0, 'vessel_7': 1.0}, 'vessel_3': {'vessel_1': 1.0}},
     'graph.neighbours.vessel_2.vessel_7', 'vessel_7'),
    ({'vessel_2': {'vessel_2': 1.0, 'vessel_1': 1.0}, 'vessel_3': {'vessel_1': 1.0}},
     'graph.neighbours.vessel_2.vessel_2', 'vessel_2'),
    ({'vessel_2': {'vessel_1': 0.0}, 'vessel_3': {'vessel_1': 1.0}},
     'graph.neighbours.vessel_2.vessel_1', 0.0),
    ({'vessel_2': {'vessel_1': 1.0}, 'vessel_3': {'vessel_1': -2.0}},
     'graph.neighbours.vessel_3.vessel_1', -2.0),
    ({'vessel_2': {'vessel_1': 'strong'}, 'vessel_3': {'vessel_1': 1.0}},
     'graph.neighbours.vessel_2.vessel_1', 'strong'),
])
def test_bad_edges_name_the_field(neighbours, field, value) -> None:
    with pytest.raises(ConfigError) as info:
        graph_from_config({'leader': 'vessel_1', 'neighbours': neighbours}, VESSELS)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.field == field and err.value == value
    assert str(err).startswith(field) and repr(value) in str(err)


def test_follower_pair_without_path_from_leader_rejected() -> None:
    """vessel_3 hears only vessel_2 and vessel_2 hears only vessel_3: a closed loop that no
    information from the leader ever enters."""
    with pytest.raises(ConfigError) as info:
        graph_from_config({'leader': 'vessel_1',
                           'neighbours': {'vessel_2': {'vessel_3': 1.0},
                                          'vessel_3': {'vessel_2': 1.0}}}, VESSELS)
    err = info.value
    assert err.field in ('graph.neighbours.vessel_2', 'graph.neighbours.vessel_3')
    assert 'no path from the leader' in str(err) and "'vessel_1'" in str(err)


def test_follower_hearing_nobody_rejected() -> None:
    with pytest.raises(ConfigError) as info:
        graph_from_config({'leader': 'vessel_1',
                           'neighbours': {'vessel_2': {'vessel_1': 1.0}}}, VESSELS)
    assert info.value.field == 'graph.neighbours.vessel_3'
    assert 'nobody' in str(info.value)


@pytest.mark.parametrize('cfg, field', [
    ({'leader': 'vessel_4', 'neighbours': {}}, 'graph.leader'),
    ({'neighbours': {}}, 'graph.leader'),
    ({'leader': 'vessel_1', 'neighbors': {}}, 'graph.neighbors'),
    ({'leader': 'vessel_1', 'neighbours': ['vessel_2']}, 'graph.neighbours'),
    ({'leader': 'vessel_1', 'neighbours': {'vessel_2': 'vessel_1'}},
     'graph.neighbours.vessel_2'),
])
def test_malformed_graph_sections_name_the_field(cfg, field) -> None:
    with pytest.raises(ConfigError) as info:
        graph_from_config(cfg, VESSELS)
    assert info.value.field == field


def test_single_vessel_graph_needs_no_neighbours() -> None:
    g = graph_from_config({'leader': 'solo'}, ('solo',))
    assert g.neighbours('solo') == {} and g.odom_topics('solo') == []
