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

* level 2 — disambiguation among several entities of the same description in one view, by where
  they are in it (:func:`view_relative_queries`): "the person on the left", "the nearest person
  sitting at the desk" (written only where the view makes the answer clear).

Negatives (:func:`negative_queries`): queries of world entities out of view, absent classes and
colours (:data:`NEGATIVE_VOCAB`), and *hard* negatives (:func:`hard_negative_queries`): an entity in
view with one fact changed ("green chair" next to a blue one, "lying person" among standing people).

Phrasings (:data:`PARAPHRASE_GROUPS`, :func:`phrasings`): each query text can be said in other words
(a synonym, "seated" for "sitting", "wearing red" for "in red", "beside" for "next to", a command
such as "go to the ..."). Every alternative is a named unit (``"group:alternative"``); a seeded
:class:`ParaphraseSplit` holds some units out of training (``dearllava grounding collect
--paraphrase-split``), so that validation can report accuracy on phrasings never trained on.

Entity facts are read from :class:`dearllava.sim.world.Entity`: ``cls``; ``attributes["color"]``;
``attributes["pose"]`` (standing / sitting / lying); ``attributes["injured"]`` (bool) or
``attributes["state"] == "injured"``; ``attributes["relation"]`` ("at the desk", "next to the bench");
``dynamic`` (a walking pedestrian).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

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
    walking: bool = False

    @classmethod
    def from_entity(cls, entity) -> EntityFacts:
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
            walking=bool(getattr(entity, "dynamic", False)),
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
    walking: bool | None = None
    view: str | None = None

    def matches(self, facts: EntityFacts) -> bool:
        """True when ``facts`` has every fact this query asks for (a view-relative query's ``view``,
        "left" / "right" / "nearest" / "farthest", is checked on the view: :func:`view_relative_queries`)."""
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
        return not (self.walking is not None and facts.walking != self.walking)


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
        if facts.walking:
            out.append(QuerySpec("walking person", 1, "person", walking=True))
        if facts.relation:
            rel = facts.relation
            for text in relation_variants(rel):
                out.append(QuerySpec(f"person {text}", 1, "person", relation=rel))
                # "walking along the aisle", "lying in the aisle": the relation already says the pose
                if facts.pose and not text.startswith(facts.pose) and not text.split()[0].endswith("ing"):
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
    return _unique_absent(cands, in_view)


def normalise_query(text: str) -> str:
    """Lower-case, single spaces, no command ("go to the", "find the": :data:`COMMAND_TEMPLATES`),
    article or trailing punctuation (for comparing queries)."""
    t = " ".join(str(text).lower().split()).rstrip(".!?")
    for tpl in sorted(COMMAND_TEMPLATES[1:], key=len, reverse=True):
        prefix = tpl.split("{q}")[0]
        if prefix and t.startswith(prefix) and tpl.endswith("{q}"):
            t = t[len(prefix):]
            break
    return _strip_article(t)


# ---------------------------------------------------------------------------------------- hard negatives
#: Colours used to change an in-view entity's colour into a hard negative ("green chair").
NEGATIVE_COLOURS: tuple[str, ...] = ("red", "green", "blue", "yellow", "orange", "purple", "white", "black", "grey",
                                     "brown")


def hard_negative_queries(in_view: list[EntityFacts]) -> list[QuerySpec]:
    """Queries that describe an entity *in view* with one fact changed, and match nothing in view:
    another colour (``"green chair"`` next to a blue one; ``"person in yellow"``), another pose
    (``"lying person"`` among standing people), or ``injured`` among uninjured people. The hardest
    "not found" cases: the class is right there. Deduplicated by text, stable order."""
    cands: list[QuerySpec] = []
    for f in in_view:
        if not f.targetable:
            continue
        name = CLASS_SYNONYMS[f.cls][0]
        for c in NEGATIVE_COLOURS:
            if c == f.color:
                continue
            if f.cls == "person":
                cands.append(QuerySpec(f"person in {c}", 1, "person", color=c))
            else:
                cands.append(QuerySpec(f"{c} {name}", 1, f.cls, color=c))
        if f.cls == "person":
            for pose in ("standing", "sitting", "lying"):
                if pose != f.pose:
                    cands.append(QuerySpec(f"{pose} person", 1 if pose != "lying" else 2, "person", pose=pose))
            if not f.injured:
                cands.append(QuerySpec("injured person", 2, "person", injured=True))
    return _unique_absent(cands, in_view)


# ---------------------------------------------------------------------------------------- view-relative (level 2)
#: View-relative forms: where the target is among the entities its base query describes in the view.
VIEW_FORMS: dict[str, str] = {"left": "the {base} on the left", "right": "the {base} on the right",
                              "nearest": "the nearest {base}", "farthest": "the farthest {base}"}


@dataclass(frozen=True)
class ViewEntity:
    """An entity as one view shows it: its facts, its normalised box (``[x1, y1, x2, y2]``, None when
    not visible), its distance from the camera (m) and whether it is clearly visible (a valid target)."""

    facts: EntityFacts
    box: tuple[float, float, float, float] | None
    distance_m: float
    clear: bool = True


def view_relative_queries(target: ViewEntity, in_view: list[ViewEntity], margin_x: float = 0.1,
                          depth_ratio: float = 1.3, min_depth_gap_m: float = 1.0) -> list[QuerySpec]:
    """Level-2 queries that single ``target`` out among several entities of one description in a view.

    For each of the target's level-1 queries without a relation (``"person"``, ``"person in red"``,
    ``"sitting person"``, ``"chair"``) that also describes another entity in ``in_view`` (so it alone
    is ambiguous), and only when every entity it describes is visible (has a box):

    * ``"the {base} on the left" / "on the right"``: the target's box centre is the leftmost /
      rightmost, at least ``margin_x`` (fraction of the image width) from the next one;
    * ``"the nearest {base}" / "the farthest {base}"``: its distance is the smallest / largest, and
      the next one is at least ``depth_ratio`` times (and ``min_depth_gap_m`` m) farther / nearer.

    Only a clearly visible target gets these; the specs carry ``view`` and level 2.
    """
    if not target.clear or target.box is None or not target.facts.targetable:
        return []
    out: list[QuerySpec] = []
    seen: set[str] = set()
    for base in queries_for(target.facts):
        if base.level != 1 or base.relation is not None or base.walking is not None \
                or base.text.split()[0] in ("someone", "somebody"):
            continue  # "the nearest someone" is not how anyone says it
        same = [v for v in in_view if v.facts.entity_id != target.facts.entity_id and base.matches(v.facts)]
        if not same or any(v.box is None for v in same):
            continue
        cx = 0.5 * (target.box[0] + target.box[2])
        ox = [0.5 * (v.box[0] + v.box[2]) for v in same]
        od = [v.distance_m for v in same]
        text = _strip_article(base.text)
        rel = {"left": min(ox) - cx >= margin_x, "right": cx - max(ox) >= margin_x,
               "nearest": min(od) >= max(depth_ratio * target.distance_m, target.distance_m + min_depth_gap_m),
               "farthest": target.distance_m >= max(depth_ratio * max(od), max(od) + min_depth_gap_m)}
        for view, ok in rel.items():
            t = VIEW_FORMS[view].format(base=text)
            if ok and t not in seen:
                seen.add(t)
                out.append(QuerySpec(t, 2, base.cls, color=base.color, pose=base.pose, injured=base.injured,
                                     view=view))
    return out


# ---------------------------------------------------------------------------------------- phrasings
#: Command templates a user wraps a query in; the first (the bare query) is canonical.
COMMAND_TEMPLATES: tuple[str, ...] = (
    "{q}", "the {q}", "find the {q}", "go to the {q}", "drive to the {q}", "navigate to the {q}",
    "where is the {q}", "locate the {q}", "take me to the {q}", "look for the {q}", "please find the {q}",
)

#: Other words for a part of a query text: group -> (canonical, alternatives ...). A group applies to a
#: query whose text contains its canonical words (whole words); each alternative is a paraphrase unit
#: ``"group:alternative"``. The canonical form is never held out, so every held-out phrasing has a seen one.
PARAPHRASE_GROUPS: dict[str, tuple[str, ...]] = {
    "person": ("person", "individual", "human being"),
    "box": ("box", "cardboard box", "package"),
    "desk": ("desk", "writing desk"),
    "chair": ("chair", "seat"),
    "shelf": ("shelf", "bookcase", "shelving unit"),
    "cabinet": ("cabinet", "storage cabinet", "locker"),
    "bush": ("bush", "hedge"),
    "rock": ("rock", "stone"),
    "lamp": ("lamp", "street lamp", "light pole"),
    "car": ("car", "automobile"),
    "pillar": ("pillar", "support column"),
    "sitting": ("sitting", "seated"),
    "lying": ("lying", "laying"),
    "walking": ("walking", "moving", "strolling"),
    "injured": ("injured", "hurt"),
    "first aid": ("who needs first aid", "in need of first aid", "who needs help"),
    "next to": ("next to", "beside", "by"),
    "at the": ("at the", "by the", "near the"),
    "in colour": ("in {c}", "wearing {c}", "dressed in {c}"),
    "on the left": ("on the left", "to the left", "on the left side"),
    "on the right": ("on the right", "to the right", "on the right side"),
    "nearest": ("nearest", "closest"),
    "farthest": ("farthest", "furthest", "most distant"),
    "template": COMMAND_TEMPLATES,
}

_COLOUR_WORDS = ("light grey", "red", "green", "blue", "yellow", "orange", "purple", "white", "black", "grey",
                 "gray", "brown", "beige", "pink", "cyan")


#: Multi-word class synonyms that contain a group's canonical word ("desk" -> "work desk").
_MULTIWORD: dict[str, tuple[str, ...]] = {
    g: tuple(n for names in CLASS_SYNONYMS.values() for n in names if " " in n and re.search(rf"\b{re.escape(g)}\b", n))
    for g in PARAPHRASE_GROUPS
}


def paraphrase_units() -> list[str]:
    """Every non-canonical paraphrase unit, ``"group:alternative"``, in a stable order."""
    return [f"{g}:{alt}" for g, alts in PARAPHRASE_GROUPS.items() for alt in alts[1:]]


@dataclass(frozen=True)
class Phrasing:
    """One way to say a query: its text and the paraphrase units it uses (``()`` = the canonical text)."""

    text: str
    units: tuple[str, ...] = ()


def _rewrites(text: str) -> list[Phrasing]:
    """The text with one group's canonical words replaced by each alternative (one group at a time)."""
    out: list[Phrasing] = []
    for g, alts in PARAPHRASE_GROUPS.items():
        if g == "template":
            continue
        if g == "in colour":
            m = re.search(r"\bin (" + "|".join(_COLOUR_WORDS) + r")\b", text)
            if m is None:
                continue
            for alt in alts[1:]:
                new = text[:m.start()] + alt.format(c=m.group(1)) + text[m.end():]
                out.append(Phrasing(new, (f"{g}:{alt}",)))
            continue
        pat = re.compile(r"\b" + re.escape(alts[0]) + r"\b")
        if not pat.search(text) or any(re.search(r"\b" + re.escape(m) + r"\b", text) for m in _MULTIWORD.get(g, ())):
            continue  # the word is part of a synonym here ("work desk", "office chair"): leave it
        for alt in alts[1:]:
            out.append(Phrasing(pat.sub(alt, text, count=1), (f"{g}:{alt}",)))
    return out


def phrasings(text: str) -> list[Phrasing]:
    """Every phrasing of a canonical query text: the text itself (first), each one-group rewrite
    (:data:`PARAPHRASE_GROUPS`), and each of these wrapped in each command template
    (:data:`COMMAND_TEMPLATES`; the article of the query is dropped inside a template). Deduplicated."""
    base = [Phrasing(text)] + _rewrites(text)
    out, seen = [], set()
    for ph in base:
        for i, tpl in enumerate(COMMAND_TEMPLATES):
            if i == 0:
                cand = ph
            else:
                cand = Phrasing(tpl.format(q=_strip_article(ph.text)), ph.units + (f"template:{tpl}",))
            if cand.text not in seen:
                seen.add(cand.text)
                out.append(cand)
    return out


@dataclass(frozen=True)
class ParaphraseSplit:
    """Paraphrase units held out of training (``dearllava grounding collect --paraphrase-split``).

    ``heldout`` is drawn with ``seed``: from each group (:data:`PARAPHRASE_GROUPS`) ``fraction`` of its
    non-canonical units on average (stochastic rounding; the canonical form never). A
    phrasing is *held out* when it uses any held-out unit; training samples never use one, and
    validation samples are tagged ``seen`` / ``heldout``.
    """

    seed: int = 0
    fraction: float = 0.34
    heldout: tuple[str, ...] = field(default=())

    @classmethod
    def draw(cls, seed: int = 0, fraction: float = 0.34) -> ParaphraseSplit:
        if not 0 < fraction < 1:
            raise ValueError(f"the held-out fraction must be in (0, 1), got {fraction}")
        rng = np.random.default_rng(seed)
        held = []
        for g, alts in PARAPHRASE_GROUPS.items():
            units = [f"{g}:{a}" for a in alts[1:]]
            # stochastic rounding: a group of n alternatives holds out fraction * n of them on average
            k = min(int(fraction * len(units) + rng.random()), len(units))
            if k:
                held.extend(units[i] for i in sorted(rng.choice(len(units), size=k, replace=False)))
        return cls(seed, fraction, tuple(held))

    def is_heldout(self, ph: Phrasing) -> bool:
        return any(u in self.heldout for u in ph.units)

    def to_dict(self) -> dict:
        return {"seed": self.seed, "fraction": self.fraction, "heldout": list(self.heldout)}

    @classmethod
    def from_dict(cls, d: dict) -> ParaphraseSplit:
        return cls(int(d.get("seed", 0)), float(d.get("fraction", 0.34)), tuple(d.get("heldout", ())))


@lru_cache(maxsize=4096)
def said_forms(text: str) -> frozenset[str]:
    """The normalised forms (:func:`normalise_query`) of a canonical query text and of its one-group
    rewrites: what a user may type for it (a command template is stripped by the normalisation)."""
    return frozenset(normalise_query(ph.text) for ph in [Phrasing(text)] + _rewrites(text))


def resolve_target(world, query: str) -> list:
    """Entities of ``world`` that ``query`` names: its normalised text (no command such as "go to
    the", no article) equals one of their generated queries or of those queries' paraphrases
    ("person seated at the desk": :func:`said_forms`). Empty when the query is not one the generator
    can write (the agent's indicators are then unknown)."""
    q = normalise_query(query)
    out = []
    for e in world.entities:
        f = EntityFacts.from_entity(e)
        if any(q in said_forms(spec.text) for spec in queries_for(f)):
            out.append(e)
    return out


def _unique_absent(cands, in_view) -> list:
    """``cands`` without repeated texts and without queries that describe an entity in view."""
    seen, out = set(), []
    for q in cands:
        if q.text in seen or any(q.matches(f) for f in in_view):
            continue
        seen.add(q.text)
        out.append(q)
    return out
