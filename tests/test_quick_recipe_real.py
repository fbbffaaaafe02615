"""Regression bound: the shipped quick recipe's false alarms over empty real
water (the four shared LTD frames), still and shaken.

Runs on the checkpoint the README's main command writes and tests
(runs/quick/last.pt: configs/quick.yaml's train.test_checkpoint; .ci/run
trains it before the tests); skipped where it or ../shared is
missing. Only empty-water clips are drawn (motion.fall_ratio=0,
motion.empty_ratio=1): every positive is a false alarm.
"""
import pytest

from thermalsynth_torch import load_config
from thermalsynth_torch.checkpoint import load_detector, read_checkpoint
from thermalsynth_torch.realeval import evaluate_real_backgrounds

from conftest import REPO

LTD = REPO.parent / "shared" / "data" / "ltd"
QUICK = load_config(REPO / "configs" / "quick.yaml")
CHECKPOINT = REPO / QUICK.train.out_dir / f"{QUICK.train.test_checkpoint}.pt"
N_CLIPS = 96
# Measured on the 96 clips each config draws, since the still clips hold the same hard negatives as the shaken ones
# (this stop): still 3.1 %, shaken 3.1 % (seeds 1 and 2 of the recipe: 5.2 / 6.3 % and 4.2 / 4.2 %), every false
# alarm in a clip with a gull, glint, boat or floating object, none in the clips without. Before that: still 3.1 %,
# shaken 2.1 % (the shipped recipe: 15,000 fresh clips an
# epoch, 2 replays, the splits' backgrounds apart; on 1,000 test clips, 97 empty: 3.1 % and 3.1 %; the recipe before
# it with the splits apart: 4.2 % and 1.0 % here, 3.1 % and 3.1 % of 97; a background per clip, splits shared: 3.1 %
# and 0 % here, 2.1 % and 1.0 % of 97; the recipe before it, 256 shared backgrounds: 2.1 % and 1.0 % here, and one
# training seed in four of it called 23 of 97 falls: README, "What the recipe can still buy"). With timed replays
# (passes: auto alone) the steps followed the machine's speed and the false alarms varied from run to run: on 97
# empty clips 1.0-2.1 % still and 1.0-8.2 % shaken over five runs, and 28 of these 96 still clips (29 %) in a CI
# run.
MAX_FALSE_ALARM_RATE = {"still": 0.05, "shaken": 0.15}
# The empty clips without any hard negative (no gull, glint, boat or floating object): what the real water alone
# makes the model call. 0 of these 55 clips for the three seeds of the shipped recipe, still and shaken; the lottery
# seed of benchmarks/recipe_variants.py (10,000 clips, README "Where the false alarms come from") calls 15 / 5 of
# them falls (and 20.9 % / 10.2 % of its 1,000 test clips' no-fall clips without a hard negative).
MAX_REAL_WATER_FALSE_ALARM_RATE = 0.05


@pytest.mark.skipif(not (LTD.is_dir() and CHECKPOINT.is_file()),
                    reason=f"needs ../shared/data/ltd and {CHECKPOINT} (train.py --config configs/quick.yaml)")
def test_quick_recipe_false_alarms_on_empty_real_water():
    ck = read_checkpoint(CHECKPOINT)
    if QUICK.train.test_checkpoint == "last" and (ck["epoch"] < QUICK.train.epochs or ck["step"] != 0):
        # last.pt is also written by an interrupted run (Ctrl-C, --stop-after-steps): not the shipped model
        pytest.skip(f"{CHECKPOINT} is of an unfinished run (epoch {ck['epoch']}, step {ck['step']})")
    ck = load_detector(CHECKPOINT, ["motion.fall_ratio=0", "motion.empty_ratio=1"], device="cpu")
    rep = evaluate_real_backgrounds(ck.model, ck.config, LTD, N_CLIPS, workers=2, device="cpu")
    for condition, bound in MAX_FALSE_ALARM_RATE.items():
        fa = rep["conditions"][condition]["false_alarm_empty"]
        assert fa["n"] == N_CLIPS
        assert fa["rate"] <= bound, f"{condition}: {fa['false_alarms']} false alarms in {fa['n']} empty real clips"
        water = rep["conditions"][condition]["per_hard_negative"]["none"]
        assert water["n"] >= N_CLIPS // 2  # most empty clips hold no hard negative
        assert water["predicted_fall_rate"] <= MAX_REAL_WATER_FALSE_ALARM_RATE, (
            f"{condition}: {water['n_predicted_fall']} of {water['n']} empty real clips without a hard negative "
            "called falls: the real water alone fires")
