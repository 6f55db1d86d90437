# Type stub of the compiled (cell, heading) search (planning/_lattice.c, whose header is the contract);
# planning/herder_room.py, the only caller, hands it C-contiguous float64 costs and uint8 flags (allowed,
# turning).
import numpy as np

def search(cost: np.ndarray, allowed: np.ndarray, turning: np.ndarray, H: int, W: int, start: int, goal: int,
           max_turn: int, turn_cost: float) -> tuple[float, bytes, bytes, int]: ...
