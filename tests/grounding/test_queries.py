from dearllava.sim.grounding_queries import (
    EntityFacts,
    QuerySpec,
    negative_queries,
    normalise_query,
    queries_for,
    unique_queries,
)

INJURED = EntityFacts(1, "person", color="red", pose="lying", injured=True, relation="next to the bench")
BYSTANDER_A = EntityFacts(2, "person", color="blue", pose="standing")
BYSTANDER_B = EntityFacts(3, "person", color="blue", pose="standing")
BENCH = EntityFacts(4, "bench", color="brown")
SITTING = EntityFacts(5, "person", color="green", pose="sitting", relation="at the desk")
RED_BOX = EntityFacts(6, "box", color="red")
WALL = EntityFacts(7, "wall", color="beige")


def texts(qs):
    return {q.text for q in qs}


def test_level2_injured_person_is_unique_among_standing_bystanders():
    qs = unique_queries(INJURED, [INJURED, BYSTANDER_A, BYSTANDER_B, BENCH])
    t = texts(qs)
    assert "injured person" in t and "the person lying next to the bench" in t
    assert "person" not in t and "human" not in t  # ambiguous with bystanders in view
    assert all(q.level == 2 for q in qs if "injured" in q.text or "lying" in q.text)


def test_level1_open_vocabulary_and_synonyms():
    t = texts(queries_for(SITTING))
    assert {"person at the desk", "person sitting at the desk", "person", "human"} <= t
    t = texts(queries_for(RED_BOX))
    assert {"red box", "crate", "red crate", "box"} <= t
    assert queries_for(WALL) == []


def test_bystanders_are_not_unique_targets():
    # two identical standing people: no query names one of them uniquely
    assert unique_queries(BYSTANDER_A, [BYSTANDER_A, BYSTANDER_B]) == []


def test_negatives_match_nothing_in_view():
    in_view = [BYSTANDER_A, BYSTANDER_B, BENCH]
    negs = negative_queries([INJURED, BYSTANDER_A, BYSTANDER_B, BENCH, SITTING, RED_BOX], in_view)
    t = texts(negs)
    assert "injured person" in t  # hard negative: people in view, none injured
    assert "red box" in t and "person at the desk" in t
    assert "person" not in t and "bench" not in t
    for q in negs:
        assert not any(q.matches(f) for f in in_view)


def test_query_spec_matching_rules():
    q = QuerySpec("person sitting at the desk", 1, "person", pose="sitting", relation="at the desk")
    assert q.matches(SITTING)
    assert not q.matches(BYSTANDER_A)
    assert not QuerySpec("red box", 1, "box", color="red").matches(EntityFacts(9, "box", color="blue"))


def test_normalise_query():
    assert normalise_query("  The Injured   person. ") == "injured person"


def test_relation_short_forms_and_no_doubled_pose():
    f = EntityFacts(8, "person", pose="sitting", relation="at the lab desk")
    t = texts(queries_for(f))
    assert {"person sitting at the lab desk", "person sitting at the desk", "person at the desk"} <= t
    g = EntityFacts(9, "person", pose="lying", injured=True, relation="lying in the aisle")
    t = texts(queries_for(g))
    assert "person lying in the aisle" in t and not any("lying lying" in x for x in t)
