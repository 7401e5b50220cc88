"""Observer plugins that fail after ``fail_at_s`` simulated seconds (tests only)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vessel_formation.observers import ObserverPlugin, gain


@dataclass(frozen=True)
class FaultyGains:
    fail_at_s: float = gain(0.5, unit='s', description='time of the failure', minimum=0.0,
                            tune=(0.1, 1.0))


class _Faulty:
    mode = 'raise'

    def __init__(self, model: Any, gains: FaultyGains, *, lag_compensation: bool = True
                 ) -> None:
        self.gains = gains
        self.estimate = np.zeros(3)

    def reset(self) -> None:
        self.estimate = np.zeros(3)

    def update(self, stamp_s: float, nu: np.ndarray, tau: np.ndarray) -> np.ndarray:
        if stamp_s >= self.gains.fail_at_s:
            if self.mode == 'raise':
                raise ZeroDivisionError('the faulty plugin divides by zero')
            return np.array([np.nan, 0.0, 0.0])
        return self.estimate.copy()


class _Nan(_Faulty):
    mode = 'nan'


RAISES = ObserverPlugin(FaultyGains, _Faulty, 'raises after fail_at_s')
NAN = ObserverPlugin(FaultyGains, _Nan, 'returns NaN after fail_at_s')
