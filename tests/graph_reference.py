"""Independent graph references for the tests (no consensus_env code)."""

import numpy as np


def roots_by_search(W: np.ndarray) -> set[int]:
    """Arms whose information reaches every arm (w_ij > 0: i receives from j), by BFS."""
    n = W.shape[0]
    out = set()
    for r in range(n):
        seen, frontier = {r}, [r]
        while frontier:
            j = frontier.pop()
            for i in np.flatnonzero(W[:, j] > 0):
                if int(i) not in seen:
                    seen.add(int(i))
                    frontier.append(int(i))
        if len(seen) == n:
            out.add(r)
    return out
