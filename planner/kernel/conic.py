"""The conic program a solver backend receives (Clarabel's form).

minimize 1/2 z'Pz + q'z subject to A z + s = b, s in K, with K the product of a zero cone, a
nonnegative cone and second-order cones, in that order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp


@dataclass
class ConicProgram:
    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    zero: int  # rows in the zero cone
    nonneg: int  # rows in the nonnegative cone
    soc: list[int]  # dimensions of the second-order cones, in order
    pattern: tuple  # equal patterns: equal sparsity of P and A
    active_rows: tuple[int, int] = field(default=(0, 0))  # (obstacle, separation) avoidance rows
