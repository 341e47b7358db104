"""Queries as users say them: phrasings, the paraphrase split (held-out phrasings never in training),
view-relative level-2 queries, hard negatives, and the seen / held-out and per-family metrics.
Sample folders are real renders (built-in worlds and a small built world)."""

import json

import numpy as np
import pytest

from dearllava.cli.main import main
from dearllava.data.grounding import GroundingDataset, read_samples
from dearllava.models.grounding.answer import format_answer, parse_answer
from dearllava.models.grounding.metrics import grounding_metrics, world_family
from dearllava.models.grounding.pipeline import evaluate_grounder
from dearllava.sim.grounding_queries import (
    COMMAND_TEMPLATES,
    PARAPHRASE_GROUPS,
    EntityFacts,
    ParaphraseSplit,
    ViewEntity,
    hard_negative_queries,
    normalise_query,
    paraphrase_units,
    phrasings,
    queries_for,
    view_relative_queries,
)


def test_phrasings_say_the_same_query_in_other_words():
    ph = {p.text: p.units for p in phrasings("person sitting at the desk")}
    assert ph["person sitting at the desk"] == ()
    assert ph["person seated at the desk"] == ("sitting:seated",)
    assert ph["go to the person sitting by the desk"] == ("at the:by the", "template:go to the {q}")
    assert ph["find the individual sitting at the desk"] == ("person:individual", "template:find the {q}")
    assert "take me to the person wearing red" in {p.text for p in phrasings("person in red")}
    # a synonym's own words are left alone ("work desk" does not become "work writing desk")
    assert not any("writing" in p.text for p in phrasings("work desk"))
    # every phrasing normalises back to the canonical query once the command is stripped ...
    assert {normalise_query(p.text) for p in phrasings("injured person") if len(p.units) == 1
            and p.units[0].startswith("template:")} == {"injured person"}
    # ... and the indicators' resolve_target accepts paraphrases and commands
    assert normalise_query("Please find the red box!") == "red box"


def test_paraphrase_split_is_seeded_and_never_holds_out_a_canonical_form():
    a, b, c = ParaphraseSplit.draw(0), ParaphraseSplit.draw(0), ParaphraseSplit.draw(1)
    assert a == b and a.heldout != c.heldout
    units = set(paraphrase_units())
    assert set(a.heldout) <= units and len(units) == sum(len(v) - 1 for v in PARAPHRASE_GROUPS.values())
    canon = {f"{g}:{alts[0]}" for g, alts in PARAPHRASE_GROUPS.items()}
    assert not canon & set(a.heldout)
    assert 0.2 < len(a.heldout) / len(units) < 0.5  # about the fraction (0.34) overall
    assert any(u.startswith("template:") for u in a.heldout) and f"template:{COMMAND_TEMPLATES[0]}" not in a.heldout
    assert ParaphraseSplit.from_dict(json.loads(json.dumps(a.to_dict()))) == a


def test_view_relative_queries_single_out_one_of_several_people():
    left = EntityFacts(1, "person", color="blue", pose="standing")
    right = EntityFacts(2, "person", color="blue", pose="standing")
    sitting = EntityFacts(3, "person", color="red", pose="sitting", relation="at the desk")
    view = [ViewEntity(left, (0.10, 0.3, 0.20, 0.9), 6.0), ViewEntity(right, (0.60, 0.3, 0.70, 0.9), 3.0),
            ViewEntity(sitting, (0.40, 0.5, 0.50, 0.8), 5.0)]
    t = {q.text: q for q in view_relative_queries(view[0], view)}
    assert {"the person on the left", "the standing person on the left", "the person in blue on the left",
            "the farthest person in blue", "the farthest standing person"} <= set(t)
    assert "the nearest person" not in t and "the person on the right" not in t  # not what the view shows
    assert "the farthest person" not in t  # the sitting person is 5 m away: 6 m is not 1.3x farther
    assert all(q.level == 2 and q.view for q in t.values())
    r = {q.text for q in view_relative_queries(view[1], view)}
    assert {"the person on the right", "the nearest person in blue", "the nearest standing person"} <= r
    # an entity whose own description is already unique gets none for it; a hidden one, none at all
    assert not any(x.startswith("the sitting person") for x in
                   (q.text for q in view_relative_queries(view[2], view)))
    assert view_relative_queries(ViewEntity(left, None, 6.0), view) == []


def test_hard_negatives_change_one_fact_of_what_is_in_view():
    chair = EntityFacts(1, "chair", color="blue")
    standing = EntityFacts(2, "person", color="yellow", pose="standing")
    t = {q.text for q in hard_negative_queries([chair, standing])}
    assert {"green chair", "red chair", "person in red", "lying person", "sitting person", "injured person"} <= t
    assert "blue chair" not in t and "person in yellow" not in t and "standing person" not in t
    for q in hard_negative_queries([chair, standing]):
        assert not q.matches(chair) and not q.matches(standing)


def test_walkers_are_not_standing_walking_people():
    f = EntityFacts(5, "person", color="orange", pose="standing", relation="walking along the aisle", walking=True)
    t = {q.text for q in queries_for(f)}
    assert {"walking person", "person walking along the aisle", "standing person"} <= t
    assert not any("standing walking" in x for x in t)


@pytest.fixture(scope="module")
def split_folder(tmp_path_factory):
    """``grounding collect`` with --paraphrase-split on real renders (two training worlds, one held-out)."""
    out = tmp_path_factory.mktemp("para")
    rc = main(["grounding", "collect", "--worlds", "indoor:1", "office:1", "--val-worlds", "campus:900",
               "--views", "12", "--size", "160", "90", "--paraphrase-split", "3", "--out", str(out)])
    assert rc == 0
    return out


def test_collect_holds_the_split_out_of_training(split_folder):
    split = ParaphraseSplit.draw(3)
    for role in ("train", "val"):
        meta = json.loads((split_folder / role / "meta.json").read_text())
        assert meta["role"] == role and ParaphraseSplit.from_dict(meta["paraphrase_split"]) == split
    train, val = read_samples(split_folder / "train"), read_samples(split_folder / "val")
    for s in train:
        assert s.extra["phrasing"] == "seen" and not set(s.extra["units"]) & set(split.heldout)
        assert s.query in {p.text for p in phrasings(s.extra["canonical"])}
    tags = [s.extra["phrasing"] for s in val]
    assert tags.count("heldout") >= 3 and tags.count("seen") >= 3
    for s in val:
        assert (s.extra["phrasing"] == "heldout") == bool(set(s.extra["units"]) & set(split.heldout))
    # paraphrases, view-relative level-2 queries and hard negatives are all there
    assert sum(bool(s.extra["units"]) for s in train) >= 0.25 * len(train)
    assert any(s.extra.get("view") for s in train + val)
    assert any(s.extra.get("negative") == "hard" for s in train + val)


def test_collect_is_reproducible(split_folder, tmp_path):
    main(["grounding", "collect", "--worlds", "indoor:1", "office:1", "--views", "12", "--size", "160", "90",
          "--paraphrase-split", "3", "--out", str(tmp_path)])
    assert (tmp_path / "train" / "samples.jsonl").read_text() == (split_folder / "train" / "samples.jsonl").read_text()


def test_collect_relation_weight_records_and_favours_queries_that_name_a_place(split_folder, tmp_path, capsys):
    main(["grounding", "collect", "--worlds", "office:1", "--views", "12", "--size", "160", "90",
          "--paraphrase-split", "3", "--relation-weight", "6", "--out", str(tmp_path)])
    weighted = read_samples(tmp_path / "train")
    plain = [s for s in read_samples(split_folder / "train") if s.world == "office:1"]
    for s in weighted + plain:  # the record names the place exactly when the canonical query does
        assert ("relation" in s.extra) == any(r in s.extra["canonical"] for r in ("at the", "along the", "in the aisle",
                                                                                    "next to the"))
        if "relation" in s.extra:
            assert s.extra["relation"].split()[-1] in s.extra["canonical"]
    share = lambda ss: sum("relation" in s.extra for s in ss) / len(ss)
    assert share(weighted) > share(plain) + 0.1
    assert main(["grounding", "collect", "--worlds", "office:1", "--views", "2", "--relation-weight", "0",
                 "--out", str(tmp_path / "bad")]) != 0
    assert "weights must be > 0" in capsys.readouterr().err


def test_metrics_split_by_phrasing_level_and_family():
    box = [0.2, 0.2, 0.6, 0.8]
    hit, miss, nf = parse_answer(format_answer_list(box)), parse_answer("[0.70, 0.10, 0.90, 0.30]"), \
        parse_answer("not found")
    answers = [hit, miss, hit, nf, hit, nf, nf, hit]
    targets = [box, box, box, None, None, box, None, box]
    levels = [1, 2, 1, 1, 2, 1, 2, 2]
    tags = ["seen", "seen", "heldout", "heldout", "seen", "heldout", "seen", None]
    worlds = ["office:900", "office:900", "campus:900", "campus:900", "office:900", "office:900", "campus:900", ""]
    m = grounding_metrics(answers, targets, levels, phrasings=tags, worlds=worlds)
    assert (m.num_positive, m.correct_positive, m.num_negative) == (5, 3, 3)
    seen, held = m.by_phrasing["seen"], m.by_phrasing["heldout"]
    # seen (the untagged last sample counts as seen): positives 0 (hit), 1 (miss), 7 (hit, level 2)
    assert (seen["num_positive"], seen["correct_positive"]) == (3, 2)
    assert seen["by_level"] == {"1": 1.0, "2": 0.5}
    assert (seen["num_negative"], seen["not_found_answers"]) == (2, 1)
    assert seen["not_found_recall"] == 0.5 and seen["not_found_precision"] == 1.0
    # held out: positives 2 (hit) and 5 (answered "not found"), negative 3 (answered "not found")
    assert (held["num_positive"], held["correct_positive"], held["accuracy_iou50"]) == (2, 1, 0.5)
    assert held["not_found_recall"] == 1.0 and held["not_found_precision"] == 0.5
    office, campus = m.by_family["office"], m.by_family["campus"]
    assert (office["num_positive"], office["correct_positive"], office["num_negative"]) == (3, 1, 1)
    assert office["not_found_recall"] == 0.0 and office["not_found_precision"] == 0.0
    assert (campus["num_positive"], campus["num_negative"], campus["not_found_recall"]) == (1, 2, 1.0)
    assert m.by_family["unknown"]["num_positive"] == 1
    assert world_family("office:900") == "office" and world_family("/data/worlds/lab") == "lab"
    assert any(line.startswith("  phrasing heldout: acc@IoU>=0.5 0.500 (1/2") for line in m.split_lines())
    # untagged samples: no phrasing split is reported
    assert grounding_metrics(answers, targets, levels).by_phrasing is None
    assert m.by_place is None


def test_metrics_split_queries_that_name_a_place():
    box = [0.2, 0.2, 0.6, 0.8]
    hit, miss, nf = parse_answer(format_answer_list(box)), parse_answer("[0.70, 0.10, 0.90, 0.30]"), \
        parse_answer("not found")
    # "person sitting at the desk" boxed on the desk (miss) twice and found once; other queries all hit
    m = grounding_metrics([miss, miss, hit, hit, hit, nf], [box, box, box, box, box, None],
                          places=[True, True, True, False, False, True])
    place, other = m.by_place["place"], m.by_place["other"]
    assert (place["num_positive"], place["correct_positive"], place["num_negative"]) == (3, 1, 1)
    assert place["not_found_recall"] == 1.0
    assert (other["num_positive"], other["accuracy_iou50"]) == (2, 1.0)
    assert any(line.startswith("  query place: acc@IoU>=0.5 0.333 (1/3") for line in m.split_lines())


def format_answer_list(box):
    from dearllava.models.grounding.answer import Box

    return format_answer(Box(*box))


class ByQueryGrounder:
    """Answers each sample's true box when its phrasing was seen, "not found" when held out: a grounder
    that never generalised to new phrasings (its answers are looked up by image and query)."""

    def __init__(self, dataset):
        self.table = {}
        for i in range(len(dataset)):
            item = dataset[i]
            held = item["sample"].extra.get("phrasing") == "heldout"
            text = "not found" if held or item["box"] is None else format_answer_list(item["box"])
            self.table[(item["rgb"].tobytes(), item["query"])] = text

    def ground(self, rgb, query):
        return parse_answer(self.table[(np.asarray(rgb).tobytes(), query)])


def test_eval_reports_seen_and_heldout_phrasings_on_real_renders(split_folder, tmp_path):
    ds = GroundingDataset(split_folder / "val")
    m, records = evaluate_grounder(ByQueryGrounder(ds), ds)
    seen, held = m.by_phrasing["seen"], m.by_phrasing["heldout"]
    assert seen["accuracy_iou50"] == 1.0 and seen["num_positive"] > 0
    assert held["num_positive"] > 0 and held["accuracy_iou50"] == 0.0
    assert set(m.by_family) == {"campus"} and m.by_family["campus"]["num_positive"] == m.num_positive
    if seen["num_negative"]:
        assert seen["not_found_recall"] == 1.0
    assert {r["phrasing"] for r in records} == {"seen", "heldout"} and records[0]["world"] == "campus:900"
    d = m.to_dict()
    assert json.loads(json.dumps(d))["by_phrasing"]["heldout"]["accuracy_iou50"] == 0.0


def test_pointing_accuracy_counts_box_centres_on_the_target():
    target = [0.2, 0.2, 0.6, 0.8]  # centre (0.4, 0.5)
    exact = parse_answer(format_answer_list(target))  # IoU 1, centre inside
    thin = parse_answer("[0.38, 0.45, 0.42, 0.55]")  # IoU 0.017 < 0.5, but its centre is on the target
    beside = parse_answer("[0.62, 0.20, 0.90, 0.80]")  # centre (0.76, 0.5): off the target
    nf = parse_answer("not found")
    m = grounding_metrics([exact, thin, beside, nf, nf], [target, target, target, target, None])
    assert (m.correct_positive, m.num_positive) == (1, 4)
    assert m.pointing_accuracy == 0.5  # exact and thin of the four positives; "not found" never points
    assert "box centre on the target 0.500" in m.summary()
    fam = grounding_metrics([exact, thin, beside], [target] * 3, worlds=["office:1"] * 3).by_family["office"]
    assert fam["pointing_accuracy"] == pytest.approx(2 / 3)
