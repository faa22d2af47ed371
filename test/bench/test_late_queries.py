"""Late queries split into those a stage's excess explains and the structural rest."""

from dftc_ros.bench.late_queries import describe, explain_late, STAGES
import numpy as np


def test_a_stage_taking_longer_explains_a_late_query_and_typical_stages_do_not():
    rng = np.random.default_rng(1)
    typical = np.array([60e-6, 40e-6, 600e-6, 200e-6, 80e-6])
    stages = typical * rng.uniform(0.97, 1.03, size=(200, len(STAGES)))
    over = np.zeros(200)
    stages[10, 2] += 400e-6   # a stall in the traversal after its last clock reading
    over[10] = 300e-6
    over[20] = 25e-6          # late with every stage at its usual time: structural
    found = explain_late({'overshoot_s': over, 'stages': stages})
    assert found['late'] == 2
    assert found['explained'] == 1 and found['stage_of_excess']['traversal'] == 1
    assert found['unexplained'] == 1
    assert found['unexplained_overshoot_max_s'] == 25e-6
    assert np.allclose(list(found['typical_s'].values()), typical, rtol=0.05)
    assert 'structural' in describe(found)
    assert describe(explain_late({'overshoot_s': np.zeros(3),
                                  'stages': np.ones((3, 5))})) == 'no late query'
