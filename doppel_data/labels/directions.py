"""Direction labels from Commons category names, shared by every stage.

Commons files photos of a building's sides under categories such as "North facade of X",
"Façade sud", "Nordseite" or "Lato est". A label is only trusted when a direction word sits
next to a facade-like noun (or is the whole name), so "North Carolina" or "Westminster" never
produce one.
"""

from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass

EN, FR, DE, ES, IT = "en", "fr", "de", "es", "it"

#: Canonical labels. Compounds join their parts with a hyphen.
LABELS = (
    "north",
    "south",
    "east",
    "west",
    "north-east",
    "north-west",
    "south-east",
    "south-west",
    "front",
    "back",
    "left",
    "right",
    "front-left",
    "front-right",
    "back-left",
    "back-right",
)

_OPPOSITE_PART = {
    "north": "south",
    "south": "north",
    "east": "west",
    "west": "east",
    "front": "back",
    "back": "front",
    "left": "right",
    "right": "left",
}


def opposite(label: str) -> str:
    """The label of the surface facing away: north-east -> south-west, front-left -> back-right."""
    return "-".join(_OPPOSITE_PART[part] for part in label.split("-"))


def _words(langs: str, label: str, *words: str) -> dict[str, tuple[str, frozenset[str]]]:
    return {w: (label, frozenset(langs.split())) for w in words}


# Direction words (after accent folding and lower-casing) -> (label, languages).
_DIRECTIONS: dict[str, tuple[str, frozenset[str]]] = {}
for _entry in (
    _words("en", "north", "north", "northern"),
    _words("en", "south", "south", "southern"),
    _words("en", "east", "east", "eastern"),
    _words("en", "west", "west", "western"),
    _words("en", "north-east", "northeast", "northeastern"),
    _words("en", "north-west", "northwest", "northwestern"),
    _words("en", "south-east", "southeast", "southeastern"),
    _words("en", "south-west", "southwest", "southwestern"),
    _words("en", "front", "front"),
    _words("en", "back", "back", "rear"),
    _words("en", "left", "left"),
    _words("en", "right", "right"),
    _words("fr it de", "north", "nord"),
    _words("fr it", "south", "sud"),
    _words("de", "south", "sud", "sued"),
    _words("fr it", "east", "est"),
    _words("fr", "west", "ouest"),
    _words("it", "west", "ovest"),
    _words("de", "east", "ost"),
    _words("de", "west", "west"),
    _words("de", "north", "norden", "nordlich", "nordliche", "nordlichen"),
    _words("de", "south", "suden", "sudlich", "sudliche", "sudlichen"),
    _words("de", "east", "osten", "ostlich", "ostliche", "ostlichen"),
    _words("de", "west", "westen", "westlich", "westliche", "westlichen"),
    _words("de", "north-east", "nordost", "nordosten"),
    _words("de", "north-west", "nordwest", "nordwesten"),
    _words("de", "south-east", "sudost", "sudosten"),
    _words("de", "south-west", "sudwest", "sudwesten"),
    _words("fr it", "north-east", "nordest"),
    _words("it", "north-west", "nordovest"),
    _words("it", "south-east", "sudest"),
    _words("it", "south-west", "sudovest"),
    _words("fr it es", "north", "septentrionale", "septentrional"),
    _words("fr it es", "south", "meridionale", "meridional"),
    _words("fr it es", "east", "orientale", "oriental"),
    _words("fr it es", "west", "occidentale", "occidental"),
    _words("es", "north", "norte"),
    _words("es", "south", "sur"),
    _words("es", "east", "este"),
    _words("es", "west", "oeste"),
    _words("es", "north-east", "noreste", "nordeste"),
    _words("es", "north-west", "noroeste"),
    _words("es", "south-east", "sureste", "sudeste"),
    _words("es", "south-west", "suroeste", "sudoeste"),
    _words("fr", "front", "avant"),
    _words("fr", "back", "arriere"),
    _words("fr", "left", "gauche"),
    _words("fr", "right", "droite"),
    _words("es", "front", "delantera", "frontal"),
    _words("es", "back", "trasera"),
    _words("es it", "back", "posterior", "posteriore"),
    _words("it", "front", "anteriore"),
    _words("es", "left", "izquierda", "izquierdo"),
    _words("es", "right", "derecha", "derecho"),
    _words("it", "left", "sinistra", "sinistro"),
    _words("it", "right", "destra", "destro"),
    _words("de", "left", "links", "linke"),
    _words("de", "right", "rechts", "rechte"),
):
    for _word, (_label, _langs) in _entry.items():
        _old = _DIRECTIONS.get(_word)
        _DIRECTIONS[_word] = (_label, _langs | _old[1]) if _old else (_label, _langs)

# Facade-like nouns -> languages.
_NOUNS: dict[str, frozenset[str]] = {}
for _lang, _nouns in (
    (
        "en",
        "facade facades side sides face faces elevation elevations view views front fronts "
        "exterior wall walls aspect portal entrance seen",
    ),
    ("fr", "facade facades cote face faces vue vues elevation flanc mur portail"),
    ("de", "fassade fassaden seite ansicht ansichten front portal blick"),
    ("es", "fachada fachadas lado cara vista vistas alzado muro portada"),
    ("it", "facciata facciate lato fianco prospetto vista veduta parete portale"),
):
    for _noun in _nouns.split():
        _NOUNS[_noun] = _NOUNS.get(_noun, frozenset()) | {_lang}

# Words allowed between a noun and the direction that follows it ("view from the north").
_CONNECTIVES = {
    EN: {"from", "the"},
    FR: {"du", "de", "la", "le", "l", "cote"},
    DE: {"von", "vom", "der", "aus", "dem"},
    ES: {"desde", "el", "la", "del", "de", "lado"},
    IT: {"da", "dal", "dalla", "del", "di", "lato"},
}
_MAX_GAP = 3
_CONJUNCTIONS = {"and", "et", "und", "y", "e", "or", "ou", "oder", "o"}
# Languages where the direction comes before the noun ("North facade", "Westliche Fassade").
_DIRECTION_FIRST = frozenset({EN, DE})
# Languages where the noun may come first ("façade sud", "lato est", "view from the north").
_NOUN_FIRST = frozenset({EN, FR, DE, ES, IT})

# A direction word followed by one of these is a place name, not a side.
_PLACE_AFTER = frozenset(
    "carolina dakota africa african korea korean america american bank berlin germany german "
    "sea pole island islands yorkshire wales sudan ossetia coast virginia macedonia holland "
    "brabant tyrol timor jerusalem london hollywood station end street road avenue gate "
    "gallery story highway village country county province district".split()
)
# ... and one preceded by these ("Upper West Side", "Gare du Nord").
_PLACE_BEFORE = {"upper", "lower", "gare", "pole", "mer", "amerique", "cap", "capo", "polo"}

_DE_COMPOUND = re.compile(
    r"^(nordost|nordwest|sudost|suedost|sudwest|suedwest|nord|sud|sued|ost|west|vorder|ruck|rueck"
    r"|hinter|links|rechts)(fassade|fassaden|seite|seiten|ansicht|ansichten|front|portal)$"
)
_DE_PREFIX = {
    "nordost": "north-east",
    "nordwest": "north-west",
    "sudost": "south-east",
    "suedost": "south-east",
    "sudwest": "south-west",
    "suedwest": "south-west",
    "nord": "north",
    "sud": "south",
    "sued": "south",
    "ost": "east",
    "west": "west",
    "vorder": "front",
    "ruck": "back",
    "rueck": "back",
    "hinter": "back",
    "links": "left",
    "rechts": "right",
}

_COMPOUNDS = {
    ("north", "east"),
    ("north", "west"),
    ("south", "east"),
    ("south", "west"),
    ("front", "left"),
    ("front", "right"),
    ("back", "left"),
    ("back", "right"),
}


@dataclass(frozen=True, kw_only=True)
class Detection:
    """What the rules made of one category name."""

    label: str | None
    """Canonical direction label, or None."""
    rule: str | None
    """Why: the rule and the words that matched, or why several matches cancelled out."""


NO_DETECTION = Detection(label=None, rule=None)


@dataclass(frozen=True)
class _Span:
    start: int
    end: int  # exclusive
    label: str
    langs: frozenset[str]


def tokenize(name: str) -> list[str]:
    """Fold accents and case and split into words; "Category:" prefixes are dropped."""
    text = unicodedata.normalize("NFKD", name)
    text = "".join(c for c in text if not unicodedata.combining(c)).casefold()
    text = re.sub(r"^\s*(category|categorie|kategorie|categoria)\s*:", " ", text)
    return re.findall(r"[^\W_]+", text)


def _spans(tokens: list[str]) -> list[_Span]:
    """Direction words, with adjacent pairs such as "north east" merged into compounds."""
    single = [_Span(i, i + 1, *_DIRECTIONS[t]) for i, t in enumerate(tokens) if t in _DIRECTIONS]
    merged: list[_Span] = []
    for span in single:
        prev = merged[-1] if merged else None
        if (
            prev is not None
            and prev.end == span.start
            and (prev.label, span.label) in _COMPOUNDS
            and prev.langs & span.langs
        ):
            merged[-1] = _Span(
                prev.start, span.end, f"{prev.label}-{span.label}", prev.langs & span.langs
            )
        else:
            merged.append(span)
    return merged


def _first(langs: frozenset[str]) -> str:
    return min(langs, key=(EN, FR, DE, ES, IT).index)


def _is_place(tokens: list[str], span: _Span) -> bool:
    after = tokens[span.end] if span.end < len(tokens) else None
    before = tokens[span.start - 1] if span.start > 0 else None
    if after in _PLACE_AFTER or before in _PLACE_BEFORE:
        return True
    # Spanish "este" is also "this": "vista de este edificio".
    return tokens[span.start] == "este" and after not in (None, "de", "del", "y")


def _noun_before(tokens: list[str], span: _Span) -> str | None:
    """The language in which a facade noun precedes the span, skipping connectives."""
    for gap in range(_MAX_GAP + 1):
        i = span.start - 1 - gap
        if i < 0:
            return None
        langs = _NOUNS.get(tokens[i], frozenset()) & span.langs & _NOUN_FIRST
        connected = all(
            any(tokens[j] in _CONNECTIVES[lang] for lang in langs) for j in range(i + 1, span.start)
        )
        if langs and connected:
            return _first(langs)
        if not any(tokens[i] in words for words in _CONNECTIVES.values()):
            return None
    return None


def _match(tokens: list[str], span: _Span) -> str | None:
    """The rule that makes this span a direction label, or None."""
    if _is_place(tokens, span):
        return None
    words = " ".join(tokens[span.start : span.end])
    after = tokens[span.end] if span.end < len(tokens) else None
    langs = _NOUNS.get(after, frozenset()) & span.langs & _DIRECTION_FIRST if after else None
    if langs:
        return f"{_first(langs)}: direction+noun '{words} {after}'"
    lang = _noun_before(tokens, span)
    if lang:
        start = max(0, span.start - _MAX_GAP - 1)
        context = " ".join(tokens[start : span.end])
        return f"{lang}: noun+direction '{context}'"
    before = tokens[span.start - 1] if span.start > 0 else None
    if span.label in ("front", "back") and after == "of" and before not in _DIRECTIONS:
        return f"en: '{words} of'"
    preceding = tokens[max(0, span.start - 2) : span.start]
    if EN in span.langs and (before == "from" or preceding == ["from", "the"]):
        return f"en: 'from the {words}'"
    return None


def _coordinated(tokens: list[str], spans: list[_Span], matched: set[int]) -> set[int]:
    """Spans joined by "and" to a matched one count too: "North and south facades"."""
    out = set(matched)
    for k in sorted(matched, reverse=True):
        while k > 0 and spans[k - 1].end + 1 == spans[k].start:
            if tokens[spans[k - 1].end] not in _CONJUNCTIONS:
                break
            k -= 1
            out.add(k)
    return out


def detect(name: str) -> Detection:
    """Label a category name, or say why not. Several different directions cancel out."""
    tokens = tokenize(name)
    hits: list[tuple[str, str]] = []
    spans = _spans(tokens)
    if len(spans) == 1 and spans[0].start == 0 and spans[0].end == len(tokens):
        return Detection(label=spans[0].label, rule=f"whole name '{' '.join(tokens)}'")
    rules = {k: _match(tokens, span) for k, span in enumerate(spans)}
    matched = {k for k, rule in rules.items() if rule}
    for k in sorted(_coordinated(tokens, spans, matched)):
        hits.append((spans[k].label, rules[k] or "coordinated with a matched direction"))
    for token in tokens:
        m = _DE_COMPOUND.match(token)
        if m:
            hits.append((_DE_PREFIX[m.group(1)], f"de: compound '{token}'"))
    labels = sorted({label for label, _ in hits})
    if not labels:
        return NO_DETECTION
    if len(labels) > 1:
        return Detection(label=None, rule="ambiguous: " + ", ".join(labels))
    return Detection(label=labels[0], rule=hits[0][1])


def direction_words() -> list[str]:
    """Every word a label can start from (folded, as :func:`tokenize` makes them): a name
    with no word that starts with one of these gets no label, which lets a vectorised
    filter skip most names before :func:`detect` runs (discover --megascenes)."""
    return sorted(set(_DIRECTIONS) | set(_DE_PREFIX))


def pair_label(a: str | None, b: str | None) -> int | None:
    """1 same direction, 0 opposite, None otherwise (unlabelled, or e.g. north vs east)."""
    if a is None or b is None or a not in LABELS or b not in LABELS:
        return None
    if a == b:
        return 1
    return 0 if opposite(a) == b else None
