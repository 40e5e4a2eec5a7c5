"""The settle study's account of robot time (the rest of the study runs in the demo test)."""

from __future__ import annotations

import pytest

from face_retarget.cli.demo_settle import (
    fixed_wait_seconds,
    own_share_note,
    time_fractions,
    wait_sentence,
)


def test_the_goal_is_the_papers_fixed_wait_and_a_robots_shorter_wait_is_reported_beside_it():
    # 600 samples of 1 s + one 60 Hz frame
    assert fixed_wait_seconds(1.0, 600) == 610.0
    assert fixed_wait_seconds(0.5, 600) == pytest.approx(310.0)
    paper = wait_sentence(1.0, 600, 122.0)
    assert paper == ("The paper's fixed wait (1 s, then one frame) would take 610 s (0.17 h): "
                     'auto uses **0.200** of it (goal: at most 0.25).')
    # a robot whose description waits 0.5 s: still judged against the paper's wait, its own
    # share beside it and marked as not judged
    short = wait_sentence(0.5, 600, 122.0)
    assert short.startswith(paper + " This robot's own fixed wait, its settle_time (0.5 s, "
                            'then one frame), would take 310 s: auto uses 0.394 of that')
    assert 'reported, not judged' in short
    # the same account for another mode (settle predict's own line)
    assert 'predict uses **0.200** of it' in wait_sentence(0.5, 600, 122.0, 'predict')


def test_time_fractions_put_the_goals_share_first():
    paper_share, own_share = time_fractions(0.5, 600, 122.0)
    assert paper_share == pytest.approx(0.2)
    assert own_share == pytest.approx(122.0 / 310.0)
    # a slower robot than the paper's: its own share is smaller, the goal's is not
    paper_share, own_share = time_fractions(2.0, 600, 305.0)
    assert paper_share == pytest.approx(0.5) and own_share < paper_share


def test_the_goal_line_names_the_robots_own_share_only_when_its_wait_differs():
    assert own_share_note(1.0, 0.2) == ''
    assert own_share_note(0.5, 0.426) == "; 0.426 of this robot's own 0.5 s wait"
