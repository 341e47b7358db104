"""Natural-language queries for simulator entities, with a precise "does this query name that entity" rule.

Each query is a :class:`QuerySpec`: its text plus the facts it asks for (class, colour, pose,
injured, relation). An entity matches a query when it has every fact the query asks for, so a
query is a valid *positive* for a render exactly when one entity in view matches it, and a valid
*negative* ("not found") when none of the entities with any pixel in view matches it.

Levels (the paper's experimental matrix):

* level 1 — open vocabulary: class and synonyms ("chair", "crate"), colour + class ("red box"),
  person + place ("person at the desk", "person sitting at the desk");
* level 2 — relational / semantic: "injured person" among standing bystanders ("person who needs
  first aid", "casualty"), "the person lying next to the bench".

Entity facts are read from :class:`dearllava.sim.world.Entity`: ``cls``; ``attributes["color"]``;
``attributes["pose"]`` (standing / sitting / lying); ``attributes["injured"]`` (bool) or
``attributes["state"] == "injured"``; ``attributes["relation"]`` ("at the desk", "next to the bench").
"""

from __future__ import annotations

from dataclasses import dataclass

#: Words users may use for a class (the first is the canonical name). Classes not listed (floor,
#: wall, ceiling, building, ...) are never grounding targets.
CLASS_SYNONYMS: dict[str, tuple[str, ...]] = {
    "person": ("person", "human", "someone"),
    "box": ("box", "crate", "carton"),
    "desk": ("desk", "work desk"),
    "table": ("table",),
    "chair": ("chair", "office chair"),
    "shelf": ("shelf", "bookshelf"),
    "cabinet": ("cabinet", "cupboard"),
    "rack": ("rack",),
    "pallet": ("pallet",),
    "tree": ("tree",),
    "bush": ("bush", "shrub"),
    "rock": ("rock", "boulder"),
    "bench": ("bench", "park bench"),
    "lamp": ("lamp", "lamp post"),
    "car": ("car", "vehicle"),
    "barrier": ("barrier",),
    "pillar": ("pillar", "column"),
}

#: Semantic (level-2) phrases for an injured person.
INJURED_PHRASES: tuple[str, ...] = (
    "injured person", "the injured person", "person who needs first aid", "wounded person", "the casualty",
)

#: Colours and classes used to make hard negatives that may not exist in a world at all.
NEGATIVE_VOCAB: tuple[tuple[str | None, str], ...] = (
    ("red", "box"), ("yellow", "box"), ("green", "chair"), ("blue", "car"), (None, "bench"), (None, "car"),
    ("orange", "barrier"), (None, "tree"), (None, "shelf"), ("purple", "cabinet"),
)


@dataclass(frozen=True)
class EntityFacts:
    """What a query can refer to about one entity."""

    entity_id: int
    cls: str
    color: str | None = None
    pose: str | None = None
    injured: bool = False
    relation: str | None = None

    @classmethod
    def from_entity(cls, entity) -> "EntityFacts":
        a = dict(getattr(entity, "attributes", {}) or {})
        injured = bool(a.get("injured", False)) or str(a.get("state", "")).lower() == "injured"
        color = a.get("color")
        rel = a.get("relation")
        return cls(
            entity_id=int(entity.id),
            cls=str(entity.cls),
            color=str(color) if isinstance(color, str) else None,
            pose=str(a["pose"]) if isinstance(a.get("pose"), str) else None,
            injured=injured,
            relation=str(rel).strip() if isinstance(rel, str) and rel.strip() else None,
        )

    @property
    def targetable(self) -> bool:
        return self.cls in CLASS_SYNONYMS


@dataclass(frozen=True)
class QuerySpec:
    """A query text and the facts it requires (None = not asked)."""

    text: str
    level: int
    cls: str
    color: str | None = None
    pose: str | None = None
    injured: bool | None = None
    relation: str | None = None

    def matches(self, facts: EntityFacts) -> bool:
        """True when ``facts`` has every fact this query asks for."""
        if facts.cls != self.cls:
            return False
        if self.color is not None and facts.color != self.color:
            return False
        if self.pose is not None and facts.pose != self.pose:
            return False
        if self.injured is not None and facts.injured != self.injured:
            return False
        if self.relation is not None and facts.relation != self.relation:
            return False
        return True


def _strip_article(text: str) -> str:
    for art in ("the ", "a ", "an "):
        if text.startswith(art):
            return text[len(art):]
    return text


def relation_variants(relation: str) -> list[str]:
    """The relation and its short form without adjectives: "at the lab desk" -> ["at the lab desk", "at the desk"]."""
    words = relation.split()
    out = [relation]
    if "the" in words:
        i = words.index("the")
        if len(words) - i > 2:
            out.append(" ".join(words[: i + 1] + words[-1:]))
    return out


def queries_for(facts: EntityFacts) -> list[QuerySpec]:
    """Every query this generator can write that the entity satisfies (empty for non-targets)."""
    if not facts.targetable:
        return []
    out: list[QuerySpec] = []
    names = CLASS_SYNONYMS[facts.cls]
    if facts.cls == "person":
        for n in names:
            out.append(QuerySpec(n, 1, "person"))
        if facts.pose:
            pose_word = {"standing": "standing", "sitting": "sitting", "lying": "lying"}.get(facts.pose, facts.pose)
            out.append(QuerySpec(f"{pose_word} person", 1 if facts.pose != "lying" else 2, "person", pose=facts.pose))
            if facts.pose == "lying":
                out.append(QuerySpec("person lying on the ground", 2, "person", pose="lying"))
        if facts.color:
            out.append(QuerySpec(f"person in {facts.color}", 1, "person", color=facts.color))
        if facts.relation:
            rel = facts.relation
            for text in relation_variants(rel):
                out.append(QuerySpec(f"person {text}", 1, "person", relation=rel))
                if facts.pose and not text.startswith(facts.pose):
                    lvl = 2 if facts.pose == "lying" else 1
                    out.append(QuerySpec(f"person {facts.pose} {text}", lvl, "person", pose=facts.pose, relation=rel))
                    if facts.pose == "lying":
                        out.append(QuerySpec(f"the person lying {text}", 2, "person", pose="lying", relation=rel))
        if facts.injured:
            for p in INJURED_PHRASES:
                out.append(QuerySpec(p, 2, "person", injured=True))
        return out
    for n in names:
        out.append(QuerySpec(n, 1, facts.cls))
        if facts.color:
            out.append(QuerySpec(f"{facts.color} {n}", 1, facts.cls, color=facts.color))
    if facts.relation:
        out.append(QuerySpec(f"{names[0]} {facts.relation}", 2, facts.cls, relation=facts.relation))
    return out


def unique_queries(target: EntityFacts, in_view: list[EntityFacts]) -> list[QuerySpec]:
    """Queries of ``target`` that no *other* entity in ``in_view`` (any pixel visible) satisfies."""
    others = [f for f in in_view if f.entity_id != target.entity_id]
    return [q for q in queries_for(target) if not any(q.matches(o) for o in others)]


def negative_queries(world_facts: list[EntityFacts], in_view: list[EntityFacts]) -> list[QuerySpec]:
    """Queries that match nothing in view: those of world entities out of view, the injured phrases,
    and :data:`NEGATIVE_VOCAB`; deduplicated by text, in a stable order."""
    cands: list[QuerySpec] = []
    for f in world_facts:
        cands.extend(queries_for(f))
    cands.extend(QuerySpec(p, 2, "person", injured=True) for p in INJURED_PHRASES)
    cands.append(QuerySpec("person lying on the ground", 2, "person", pose="lying"))
    for color, c in NEGATIVE_VOCAB:
        cands.append(QuerySpec(f"{color} {c}" if color else c, 1, c, color=color))
    seen, out = set(), []
    for q in cands:
        if q.text in seen or any(q.matches(f) for f in in_view):
            continue
        seen.add(q.text)
        out.append(q)
    return out


def normalise_query(text: str) -> str:
    """Lower-case, single spaces, no article or trailing punctuation (for comparing queries)."""
    t = " ".join(str(text).lower().split()).rstrip(".!?")
    return _strip_article(t)
