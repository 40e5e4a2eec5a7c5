"""BENCHMARKS.md's section on the live face, and its goals (issue 11, part 4)."""

from __future__ import annotations

from typing import Any

from face_retarget.evaluation.metrics import RatioCI

MOTION_GOAL_MS = 150.0     # median motion to mimic, default driver and method
TRACKING_GOAL = 1.25       # tracking BD at most this times the static BD of the same frames
STREAM_GOAL = 1.05         # the live default's BD at most this times the offline method's


def live_runs(results: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """(optimiser method, run) for every live-face run, in the order measured."""
    out = []
    for method, run in (results['end_to_end'].get('runs') or {}).items():
        for live in ((run.get('then') or {}).get('runs') or []):
            out.append((method, live))
    return out


def _optimiser(method: str, run: dict[str, Any], default: str | None) -> str:
    variant = ', '.join(f'{k} {v}' for k, v in run['optimiser'].items())
    mark = ' (default)' if method == default and not variant else ''
    return method + (f' ({variant})' if variant else '') + mark


def render_live(results: dict[str, Any]) -> list[str]:
    """The section's lines."""
    live = results.get('live_face') or {}
    lines = ['', '## The live face: what a person sees', '']
    if live.get('status') != 'measured':
        return [*lines, f'- {live.get("status", "not measured")}']
    lines += [
        f'The whole graph of the end-to-end run, with the virtual face moving in real time '
        f'(docs/NODES.md, `virtual_face`), driven from {live["source"]}. The phone is this '
        'process; the face is read by its camera (60 Hz, each frame delivered one frame late, '
        f'{_latency_ms(results):.1f} ms). A person watching sees the face itself, so the '
        'figures are taken **at the face**: each camera frame at the time it was captured. The '
        'same figures as the camera delivers the frames (its latency included) are given '
        'beside them ("delivered"). Each driver setting is set on the running driver through '
        'its parameters.',
        '',
        '- **motion to mimic**: from the first frame of a new expression until the face\'s '
        'reading has covered 90% of its way from the old expression\'s reading to the new '
        'one\'s (pairs where the face barely moved are skipped, counted);',
        '- **tracking**: at every camera frame, BD between the phone\'s frame now (calibrated) and '
        'the face now, over the static closed-loop BD of the same frames (each solved offline, '
        'read settled); also at the lag that minimises it;',
        '- **jitter**: mean |change| of the applied commands per control tick (actuator units; '
        'per second = per tick x rate);',
        '- **simulated**: the same stretch through `evaluation.live_path`, the live path '
        'simulated without ROS (the driver\'s and the face\'s own code on one clock, the commands '
        'solved beforehand; the software latency is the same graph\'s measured 60 Hz stream '
        f'latency as a constant plus an exponential, {_timing(results)}; the mean of 2 seeds '
        'of clock phases and jitter): its tracking ratio at the face (delivered), a check of '
        'the simulation against the graph, so that settings can be tried in seconds.',
        '',
        'Before the face is measured, the phone holds the take\'s own neutral and the graph '
        'is calibrated on it (the end-to-end run before calibrated it for its own take), so '
        'the graph is asked for the targets it is scored on: largest difference between the '
        f'graph\'s neutral and the take\'s {_neutral_error(results):.1e}.',
        '',
        '| optimiser | driver | motion to mimic p50 / p90 ms (n); delivered p50 | tracking BD / '
        'static | ratio now (delivered) | best lag ms (ratio there) | jitter per tick (per s) | '
        'simulated ratio (delivered) |',
        '| --- | --- | --- | --- | --- | --- | --- | --- |',
    ]
    for method, run in live_runs(results):
        m, t = run['motion_to_mimic'], run['tracking']
        dm, dt = _delivered(run)
        default = live.get('default_method')
        rate = run['driver']['control_rate']
        never = f', {m["missed"]:.0f} never' if m['missed'] else ''
        lines.append(
            f'| {_optimiser(method, run, default)} | {run["driver_text"]} | {m["p50_ms"]:.0f} / '
            f'{m["p90_ms"]:.0f} ({m["n"]:.0f}{never}); {dm["p50_ms"]:.0f} | '
            f'{t["bd_now"]:.3f} / {t["static_bd"]:.3f} | {t["ratio_now"]:.2f} '
            f'({dt["ratio_now"]:.2f}) | {t["best_lag_ms"]:.0f} ({t["ratio_best_lag"]:.2f}) | '
            f'{run["jitter_per_tick"]:.2f} ({run["jitter_per_tick"] * rate:.0f}) | '
            f'{_simulated(run)} |')
    goal = next((run.get('goal_tracking') for _, run in live_runs(results)
                 if run.get('goal_tracking')), None)
    if goal:
        lines += ['', f'The default (first row) streamed once more for the tracking goal: '
                  f'{live.get("goal_source")}, {goal["frames"]} camera frames scored. At the '
                  f'face: {_goal_line(goal)}. As delivered: {_goal_line(goal.get("delivered"))}. '
                  'Intervals: paired block bootstrap over time, both BDs resampled on the same '
                  'blocks; 2.5 and 97.5 percentiles.']
    acc = live.get('stream_accuracy')
    if acc:
        lines += ['', f'The optimiser node\'s solver fed every one of {acc["frames"]} frames of '
                  'the take in order (ROS-free, so no frame is skipped), closed-loop BD against '
                  f'the offline method on the same frames (offline BD {acc["offline_bd"]:.4f}):', '',
                  '| solver | BD | / offline | ms per frame | warm start kept |',
                  '| --- | --- | --- | --- | --- |']
        for mode, row in acc['modes'].items():
            lines.append(f'| {mode} | {row["bd"]:.4f} | {row["ratio"]:.3f} | '
                         f'{row["ms_per_frame"]:.1f} | {row["warm_kept"]} |')
    return lines


def live_goals(results: dict[str, Any]) -> list[str]:
    """Issue 11's live goals on the shipped defaults: the optimiser's default method for this
    model with the default driver (the first run of that method)."""
    def verdict(ok: bool) -> str:
        return 'met' if ok else '**not met**'

    live = results.get('live_face') or {}
    runs = live_runs(results)
    if live.get('status') != 'measured' or not runs:
        return [f'live face goals: {live.get("status", "not measured")}']
    default = live.get('default_method')
    method, first = next(((m, r) for m, r in runs if m == default and not r['optimiser']), runs[0])
    m, (dm, _) = first['motion_to_mimic'], _delivered(first)
    # judged on the long stream where there is one (several stretches, with an interval)
    t = first.get('goal_tracking') or first['tracking']
    delivered = t.get('delivered') or _delivered(first)[1]
    out = [
        f'motion to mimic median <= {MOTION_GOAL_MS:g} ms ({first["driver_text"]}, {method}): '
        f'{m["p50_ms"]:.0f} ms at the face ({dm["p50_ms"]:.0f} ms as delivered), '
        f'{verdict(m["p50_ms"] <= MOTION_GOAL_MS)}',
        f'tracking BD <= {TRACKING_GOAL:g}x static: {_ratio(t)} at the face; as delivered: '
        f'{_ratio(delivered)}; judged at the face: {verdict(t["ratio_now"] <= TRACKING_GOAL)}',
    ]
    acc = live.get('stream_accuracy')
    row = 'amortized_refine' if default == 'amortized_refine' else 'best'
    if acc and row in acc['modes']:
        ratio = acc['modes'][row]['ratio']
        out.append(f'the live default ({default}{", warm start best" if row == "best" else ""}) '
                   f'within {100 * (STREAM_GOAL - 1):.0f}% of the offline BD (or below): '
                   f'{ratio:.3f}x, {verdict(ratio <= STREAM_GOAL)}')
    return out


def _ratio(t: dict[str, Any]) -> str:
    """A tracking ratio, with its interval and verdict where it has one."""
    text = f'{t["ratio_now"]:.3f}x'
    if 'ratio_interval' in t:
        ci = t['ratio_interval']
        text += (f' [{ci["low"]:.3f}, {ci["high"]:.3f}] over {t["seconds"]:.0f} s of the take '
                 f'({RatioCI.from_json(ci).verdict(TRACKING_GOAL)})')
    return text


def _goal_line(goal: dict[str, Any] | None) -> str:
    """One long stream's tracking: the ratio, its interval, each stretch's, the best lag."""
    if not goal:
        return 'not measured'
    ci = goal['ratio_interval']
    stretches = ', '.join(f'{r:.3f}' for r in goal['stretch_ratios'])
    return (f'tracking BD {goal["bd_now"]:.3f} / static {goal["static_bd"]:.3f}, ratio now '
            f'**{goal["ratio_now"]:.3f}** [{ci["low"]:.3f}, {ci["high"]:.3f}] '
            f'({goal["block_seconds"]:g} s blocks); each stretch: {stretches}; best lag '
            f'{goal["best_lag_ms"]:.0f} ms (ratio there {goal["ratio_best_lag"]:.2f})')


def _delivered(run: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """A run's motion and tracking as the camera delivered the frames."""
    return run['delivered']['motion_to_mimic'], run['delivered']['tracking']


def _simulated(run: dict[str, Any]) -> str:
    """A run's simulated tracking ratios, or nothing where it was not simulated."""
    sim = run.get('simulated')
    return f'{sim["ratio_now"]:.2f} ({sim["ratio_delivered"]:.2f})' if sim else ''


def _timing(results: dict[str, Any]) -> str:
    """The simulated software timing, in words."""
    sims = [run['simulated'] for _, run in live_runs(results) if run.get('simulated')]
    if not sims:
        return 'not run'
    t = sims[-1]['timing']   # the default method's graph
    return (f'here {1000 * t["latency"]:.1f} ms plus {1000 * t["latency_jitter"]:.1f} ms on '
            f'average, and ticks late by {1000 * t["tick_jitter"]:g} ms on average')


def _latency_ms(results: dict[str, Any]) -> float:
    """The camera latency the live-face figures were taken at the face with."""
    return max((run.get('camera_latency_ms', 0.0) for _, run in live_runs(results)), default=0.0)


def _neutral_error(results: dict[str, Any]) -> float:
    """The worst calibration mismatch of the live-face graphs (inf where one never matched)."""
    return max((run.get('neutral_error', float('inf')) for _, run in live_runs(results)),
               default=float('inf'))
