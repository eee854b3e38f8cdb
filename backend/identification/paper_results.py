"""The paper's own cross-validation figures (Baisero et al., Table I), to print beside ours.

t_lklh is a fraction (0.952 = 95.2 %), KL in nats per identification. Environment rows come
from leave-one-environment-out, category rows (gamma_1..gamma_5) from leave-one-category-out.
"""

from __future__ import annotations

#: Environment name -> (t_lklh, KL).
PAPER_ENVIRONMENTS: dict[str, tuple[float, float]] = {
    "e1_1": (0.952, 0.04),
    "e1_2": (0.950, 0.04),
    "e1_3": (0.935, 0.05),
    "e1_4": (0.949, 0.04),
    "e1_5": (0.960, 0.04),
    "e2_1": (0.764, 0.39),
    "e2_2": (0.884, 0.16),
    "e2_3": (0.765, 0.36),
    "e2_4": (0.935, 0.08),
    "e2_5": (0.892, 0.23),
    "e3_1": (0.920, 0.12),
    "e3_2": (0.915, 0.14),
    "e3_3": (0.903, 0.18),
    "e3_4": (0.889, 0.21),
    "e3_5": (0.898, 0.18),
    "e4_1": (0.927, 0.11),
    "e4_2": (0.924, 0.16),
    "e4_3": (0.916, 0.11),
    "e4_4": (0.889, 0.19),
    "e4_5": (0.920, 0.11),
    "e5_1": (0.820, 0.29),
    "e5_2": (0.784, 0.32),
}

#: Category number -> (t_lklh, KL), leave-one-category-out.
PAPER_CATEGORIES: dict[int, tuple[float, float]] = {
    1: (0.949, 0.04),
    2: (0.855, 0.24),
    3: (0.903, 0.17),
    4: (0.915, 0.13),
    5: (0.805, 0.31),
}

#: The table's "Avg" row.
PAPER_AVERAGE: tuple[float, float] = (0.863, 0.22)
