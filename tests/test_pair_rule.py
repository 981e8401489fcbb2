"""The pair rule (``labels/pairs.label_pairs``), tested directly: the rows every pair maker
writes (mine-pairs from its own matching, megascenes from a published database, adopt from
hloc) come from it, and the CLI tests reach it only through whole runs."""

from __future__ import annotations

import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from doppel_data.labels.directions import pair_label
from doppel_data.labels.pairs import label_pairs

SIDES = ["north", "south", "east", "west", None]
NAMES = [f"pictures/{k}.jpg" for k in range(6)]


def _raw(rows: list[tuple[int, int, int]]) -> pd.DataFrame:
    """A database's pairs, as ``Database.pairs`` gives them: names, keypoints, matches."""
    return pd.DataFrame(
        {
            "name_a": [NAMES[a] for a, _, _ in rows],
            "name_b": [NAMES[b] for _, b, _ in rows],
            "n_kp_a": [100 + a for a, _, _ in rows],
            "n_kp_b": [100 + b for _, b, _ in rows],
            "n_raw_matches": [n + 5 for _, _, n in rows],
            "n_inliers": [n for _, _, n in rows],
            "config": [2] * len(rows),
        }
    )


pairs_of_names = st.lists(
    st.tuples(st.integers(0, 5), st.integers(0, 5), st.integers(0, 60)).filter(
        lambda t: t[0] != t[1]
    ),
    max_size=20,
    unique_by=lambda t: tuple(sorted(t[:2])),
)
photo_of = st.lists(st.sampled_from(["p0", "p1", "p2", "p3"]), min_size=6, max_size=6)
side_of = st.lists(st.sampled_from(SIDES), min_size=6, max_size=6)


@settings(max_examples=60, deadline=None)
@given(pairs_of_names, photo_of, side_of, st.integers(1, 40))
def test_the_pair_rule(
    rows: list[tuple[int, int, int]], photos: list[str], sides: list[str | None], least: int
) -> None:
    """One row a pair of distinct photos, ordered by id, the copy with most inliers; its
    label from the two directions; verified at ``least`` inliers; and the same rows whichever
    way round the database stored each pair."""
    ids = pd.Series(photos, index=NAMES)
    directions = pd.Series(sides, index=NAMES, dtype=object)
    out = label_pairs("s", _raw(rows), ids, directions, least)
    flipped = [(b, a, n) for a, b, n in rows]
    again = label_pairs("s", _raw(flipped), ids, directions, least)
    assert out.drop(columns=["n_kp_a", "n_kp_b"]).equals(again.drop(columns=["n_kp_a", "n_kp_b"]))
    assert (out["image_a"] < out["image_b"]).all()
    assert not out.duplicated(["image_a", "image_b"]).any()
    for r in out.itertuples():
        copies = [n for a, b, n in rows if {photos[a], photos[b]} == {r.image_a, r.image_b}]
        assert r.n_inliers == max(copies)
        assert bool(r.verified) == (r.n_inliers >= least)
        expected = pair_label(r.direction_a, r.direction_b)
        assert (pd.isna(r.label) and expected is None) or r.label == expected
    distinct = {tuple(sorted((photos[a], photos[b]))) for a, b, _ in rows if photos[a] != photos[b]}
    assert len(out) == len(distinct)


def test_names_the_ids_leave_out_give_no_pair() -> None:
    """A database image that is no photo of the scene (not in ``ids``) is in no pair."""
    ids = pd.Series(["p0", "p1"], index=NAMES[:2])
    directions = pd.Series(["north", "south"], index=NAMES[:2], dtype=object)
    out = label_pairs("s", _raw([(0, 1, 30), (0, 2, 50), (3, 4, 80)]), ids, directions, 15)
    assert list(zip(out["image_a"], out["image_b"], out["label"], strict=True)) == [("p0", "p1", 0)]


def test_a_photos_label_comes_from_the_graph_walk_of_its_subcategories() -> None:
    """MegaScenes' subcategory graph, walked from the main category (a cycle and a category
    the graph lacks included): a photo takes its subcategory's label, inherited downwards;
    two different labels give none, with the rule saying why."""
    from doppel_data.bucket.metadata import Subcategories
    from doppel_data.bucket.photos import category_nodes, photo_label

    graph = {
        "Big_Ben": ["North_side_of_Big_Ben", "South_side_of_Big_Ben"],
        "North_side_of_Big_Ben": ["Clock_faces_seen_from_here", "Big_Ben"],  # a cycle
        "South_side_of_Big_Ben": [],
    }
    nodes = category_nodes(Subcategories(main="Big_Ben", graph=graph), {"Stray_category"})
    by_title = {n.title: n for n in nodes}
    assert len(nodes) == len(by_title) == 5  # each category once, the stray one included
    assert by_title["Stray category"].parent_id == 0
    assert photo_label(["Clock_faces_seen_from_here"], by_title)[0] == "north"  # inherited
    assert photo_label(["South_side_of_Big_Ben"], by_title)[0] == "south"
    label, rule = photo_label(["North_side_of_Big_Ben", "South_side_of_Big_Ben"], by_title)
    assert label is None and rule.startswith("conflicting labels")
    assert photo_label(["Stray_category"], by_title) == (None, None)
