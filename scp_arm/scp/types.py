"""The engine's array type: float64 arrays of any shape (the engine imports nothing of the arm)."""

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
