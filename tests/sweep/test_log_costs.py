"""``--keep-logs failed``'s adaptive strategy (``auto``, the default): each worker picks,
run by run, the cheaper of re-running failures with a log and logging every run, from
what its runs cost it and how many failed (cubix_mission.sweep.worker.LogCosts)."""

import pytest

from cubix_mission.sweep.worker import LogCosts, run_one


def costs(bare: float, logged: float, runs: int, failed: int) -> LogCosts:
    c = LogCosts()
    for i in range(runs):
        c.add(bare, logged=False)
        c.outcome(i < failed)
    c.add(logged, logged=True)
    return c


@pytest.mark.parametrize(
    ("runs", "failed", "expected"),
    # bare 1 s, logged 2 s: rerun costs 1 + 2 f, delete 2, so delete once f > 1/2;
    # f counts a prior of one failure in two runs: (failed + 1) / (runs + 2)
    [(10, 2, "rerun"), (10, 5, "rerun"), (10, 6, "delete"), (10, 9, "delete"), (0, 0, "rerun")],
)
def test_it_takes_the_cheaper_strategy_for_the_failures_seen(runs, failed, expected):
    c = costs(1.0, 2.0, runs, failed)
    share = (failed + 1) / (runs + 2)
    assert (1.0 + share * 2.0 > 2.0) == (expected == "delete")  # the closed form
    assert c.choose() == expected


def test_until_both_costs_are_known_it_reruns():
    c = LogCosts()
    for _ in range(5):
        c.add(1.0, logged=False)
        c.outcome(True)  # every run failed, but no logged run measured yet
    assert c.choose() == "rerun"
    c.add(1.2, logged=True)  # a log that costs little: logging every run is cheaper
    assert c.choose() == "delete"


def test_an_unknown_strategy_is_refused(tmp_path):
    with pytest.raises(ValueError, match="log strategy 'keep': choose auto, rerun, delete"):
        run_one(None, 0, tmp_path, strategy="keep")
