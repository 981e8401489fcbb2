"""The review page: one self-contained HTML file (inline style and script, no network), made
from the files in ``assets/`` so that an editor and a linter see HTML, CSS and JavaScript."""

import json
from importlib import resources
from string import Template

from doppel_data.labels.directions import LABELS, opposite


def _asset(name: str) -> str:
    return (resources.files(__package__) / "assets" / name).read_text(encoding="utf-8")


def render() -> str:
    """The page, with the opposite of every direction label for its ``o`` key."""
    opposites = json.dumps({label: opposite(label) for label in LABELS}).replace("</", "<\\/")
    return Template(_asset("page.html")).substitute(
        style=_asset("page.css"), script=_asset("page.js"), opposite=opposites
    )


PAGE = render()
