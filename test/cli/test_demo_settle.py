"""The settle study's account of robot time (the rest of the study runs in the demo test)."""

from __future__ import annotations

from face_retarget.cli.demo_settle import fixed_wait_seconds, wait_sentence


def test_the_fixed_wait_is_the_robots_own_and_a_shorter_one_also_gets_the_papers_share():
    # 600 samples of 1 s + one 60 Hz frame
    assert fixed_wait_seconds(1.0, 600) == 610.0
    paper = wait_sentence(1.0, 600, 122.0)
    assert paper.startswith("The paper's fixed wait (1 s, then one frame) would take 610 s")
    assert 'auto uses **0.200** of it (goal: at most 0.25)' in paper
    assert "this robot's settle_time" not in paper
    # a robot whose description waits 0.5 s: judged against its own wait, the paper's beside
    short = wait_sentence(0.5, 600, 122.0)
    assert short.startswith("The fixed wait, this robot's settle_time (0.5 s, then one frame), "
                            'would take 310 s')
    assert 'auto uses **0.394** of it' in short and 'The goal is judged against this wait.' in short
    assert 'The paper waits 1 s (610 s here): auto uses 0.200 of that.' in short
    # the same account for another mode (settle predict's own line)
    assert 'predict uses **0.394** of it' in wait_sentence(0.5, 600, 122.0, 'predict')
