"""Direction rules: real Commons-style names, and properties over generated ones."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from doppel_data.labels.directions import LABELS, detect, opposite, tokenize

LABELLED = [
    ("Category:North facade of the Arc de Triomphe de l'Étoile", "north"),
    ("South side of Big Ben", "south"),
    ("Eastern elevation of the Berliner Dom", "east"),
    ("West front of Wells Cathedral", "west"),
    ("Views from the north-east", "north-east"),
    ("Sydney Harbour Bridge from the south", "south"),
    ("Front left view of Sleeping Beauty Castle", "front-left"),
    ("Back of Buckingham Palace", "back"),
    ("Rear side", "back"),
    ("North", "north"),
    ("Nord-Est", "north-east"),
    ("Façade sud de Notre-Dame de Paris", "south"),
    ("Façade orientale du Panthéon", "east"),
    ("Vue du nord-ouest", "north-west"),
    ("Côté gauche", "left"),
    ("Nordfassade des Berliner Doms", "north"),
    ("Berliner Dom - Südseite", "south"),
    ("Ostansicht", "east"),
    ("Ansicht von Westen", "west"),
    ("Rückseite des Schlosses", "back"),
    ("Westliche Fassade", "west"),
    ("Fachada oeste de la Catedral", "west"),
    ("Fachada este de la Catedral", "east"),
    ("Vista desde el sur", "south"),
    ("Lado izquierdo", "left"),
    ("Lato est del Duomo", "east"),
    ("Facciata nord-ovest", "north-west"),
    ("Prospetto posteriore", "back"),
    ("Vista da sud", "south"),
]
UNLABELLED = [
    "North Carolina State Capitol",
    "South Africa",
    "West Bank barrier",
    "Westminster Abbey",
    "East Berlin",
    "Upper West Side",
    "Gare du Nord",
    "North Sea coast",
    "Left Bank of the Seine",
    "Vista de este edificio",
    "Ostsee",
    "Südafrika",
    "Interior of the cathedral",
    "Right of way",
]


@pytest.mark.parametrize(("name", "label"), LABELLED)
def test_real_names_get_their_label(name: str, label: str) -> None:
    got = detect(name)
    assert got.label == label, got
    assert got.rule


@pytest.mark.parametrize("name", UNLABELLED)
def test_place_names_and_other_words_get_none(name: str) -> None:
    assert detect(name).label is None


def test_two_directions_cancel_out() -> None:
    got = detect("North and south facades")
    assert got.label is None and got.rule == "ambiguous: north, south"


def test_opposites() -> None:
    assert opposite("north") == "south"
    assert opposite("north-east") == "south-west"
    assert opposite("front-left") == "back-right"
    assert all(opposite(opposite(label)) == label for label in LABELS)


# --- properties -------------------------------------------------------------------------
EN = {
    "north": "north",
    "south": "south",
    "east": "east",
    "west": "west",
    "northeast": "north-east",
    "south-west": "south-west",
    "front": "front",
    "rear": "back",
    "left": "left",
    "right": "right",
}
EN_NOUNS = ["facade", "façade", "side", "face", "elevation", "view"]
ROMANCE = {
    "fr": (
        ["façade", "côté", "vue", "élévation"],
        {
            "nord": "north",
            "sud": "south",
            "est": "east",
            "ouest": "west",
            "nord-est": "north-east",
            "sud-ouest": "south-west",
        },
    ),
    "es": (
        ["fachada", "lado", "vista"],
        {
            "norte": "north",
            "sur": "south",
            "oeste": "west",
            "noroeste": "north-west",
            "sureste": "south-east",
        },
    ),
    "it": (
        ["facciata", "lato", "prospetto"],
        {
            "nord": "north",
            "sud": "south",
            "est": "east",
            "ovest": "west",
            "nord-ovest": "north-west",
        },
    ),
}
DE = {
    "Nord": "north",
    "Süd": "south",
    "Ost": "east",
    "West": "west",
    "Nordost": "north-east",
    "Südwest": "south-west",
    "Rück": "back",
    "Vorder": "front",
}
DE_NOUNS = ["fassade", "seite", "ansicht"]

# landmark-like words that are not direction words, nouns or place guards
landmark = st.lists(
    st.sampled_from(
        [
            "Notre-Dame",
            "de",
            "Paris",
            "Berliner",
            "Dom",
            "St.",
            "Vitus",
            "(1889)",
            "Cathedral",
            "Castle",
            "Palace",
            "Kraków",
            "Łódź",
            "Arc",
            "Triomphe",
        ]
    ),
    min_size=0,
    max_size=4,
).map(" ".join)
case = st.sampled_from([str, str.lower, str.upper, str.title])


@given(word=st.sampled_from(sorted(EN)), noun=st.sampled_from(EN_NOUNS), where=landmark, c=case)
def test_english_direction_before_noun(word: str, noun: str, where: str, c) -> None:
    assert detect(c(f"{word} {noun} of {where}")).label == EN[word]


@given(
    lang=st.sampled_from(sorted(ROMANCE)),
    data=st.data(),
    where=landmark,
    c=case,
)
def test_romance_noun_before_direction(lang: str, data, where: str, c) -> None:
    nouns, words = ROMANCE[lang]
    noun, word = data.draw(st.sampled_from(nouns)), data.draw(st.sampled_from(sorted(words)))
    assert detect(c(f"{where} - {noun} {word}")).label == words[word]


@given(prefix=st.sampled_from(sorted(DE)), noun=st.sampled_from(DE_NOUNS), where=landmark)
def test_german_compounds(prefix: str, noun: str, where: str) -> None:
    assert detect(f"{prefix}{noun} {where}").label == DE[prefix]


@given(
    word=st.sampled_from(["North", "South", "East", "West"]),
    place=st.sampled_from(["Carolina", "Dakota", "Africa", "Korea", "Bank", "Berlin", "Sea"]),
    noun=st.sampled_from(["", " side", " facade"]),
    where=landmark,
)
def test_place_names_never_label(word: str, place: str, noun: str, where: str) -> None:
    assert detect(f"{where} {word} {place}{noun}".strip()).label is None


@given(where=landmark)
def test_names_without_direction_words_get_none(where: str) -> None:
    assert detect(where).label is None


@given(text=st.text(max_size=60))
def test_any_text_is_handled(text: str) -> None:
    got = detect(text)
    assert got.label is None or got.label in LABELS
    assert all(t == t.casefold() for t in tokenize(text))


@given(st.text(alphabet=st.characters(codec="utf-8", categories=("L", "N", "Zs")), max_size=40))
def test_exclusion_ignores_case_underscores_and_what_is_around_it(text: str) -> None:
    from doppel_data.labels.subjects import excluded

    assert excluded(text.upper()) == excluded(text) == excluded(text.replace(" ", "_"))
    assert excluded(f"North facade {text} in art") is not None
    assert excluded(f"Media from {text}") is not None
