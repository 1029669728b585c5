"""``scripts/route_excess.py``'s nearest-first walk, on layouts whose walks are known by hand."""

import numpy as np
from conftest import load_script

route_excess = load_script("route_excess")


def test_nearest_first_follows_shortest_paths_around_walls_and_only_the_given_kind():
    walls = np.zeros((3, 5), bool)
    walls[0:2, 1] = True  # a wall right of the start: (0, 2) is 6 steps away, not 2
    items = np.zeros((1, 3, 5), np.int64)
    items[0, 0, 2] = 1  # 6 steps from (0, 0) around the wall
    items[0, 2, 0] = 1  # 2 steps: the nearest, first
    items[0, 0, 4] = 2  # another objective's: not walked to
    # (0,0) -> (2,0): 2; (2,0) -> (0,2): 4; total 6
    lengths = route_excess.nearest_first_lengths(walls, np.array([[0, 0]]), items, kind=1)
    assert lengths.tolist() == [6]
    lengths = route_excess.nearest_first_lengths(walls, np.array([[0, 0]]), items, kind=2)
    assert lengths.tolist() == [2 + 4 + 2]  # down, along the bottom row and up to (0, 4)


def test_nearest_first_can_be_longer_than_the_best_order():
    # a corridor, start at column 2. Items at 1, 4, 5: left first (1) then right (3 + 1) = 5,
    # the best order too. Items at 0, 3, 5: the nearest (3, 1 step) then 5 (2) then back to
    # 0 (5) = 8, against 0 first (2) then 3 (3) and 5 (2) = 7. No ties on either walk.
    walls = np.zeros((1, 6), bool)
    items = np.zeros((2, 1, 6), np.int64)
    items[0, 0, [1, 4, 5]] = 1
    items[1, 0, [0, 3, 5]] = 1
    lengths = route_excess.nearest_first_lengths(walls, np.array([[0, 2], [0, 2]]), items, 1)
    assert lengths.tolist() == [5, 8]
