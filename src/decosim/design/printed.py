"""The gains printed in thesis sections 3.4.1, 3.4.3 and 3.4.4, as "algorithms".

Not designs: with the thesis parameters the LMIs of Algorithms 3-2/3-4/3-6
return gains of order 1e-6 (readings R3.7, R3.11), so the three designs give
the same run. The printed gains are what produce Table 3-1's force ranges
(-20 … 20, -400 … 600, -150 … 150 N), so ``design = "3-2-printed"`` (and 3-4,
3-6) uses them for the 3-floor building of section 3.4, to compare with our
LMI designs. They apply to three subsystems of two states (x, v) and one input.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from decosim.design._lmi import DesignResult
from decosim.design.model import InterconnectedModel, SubsystemModel
from decosim.errors import ConfigError

__all__ = ["ALGORITHMS", "PRINTED", "printed_3_2", "printed_3_4", "printed_3_6"]

#: section -> gains: 3-2 and 3-4 one 1x2 k_i per floor; 3-6 the 3x6 overlapping K (rows = floors)
PRINTED: dict[str, np.ndarray] = {
    # section 3.4.1: k1 = k2 = [1.0493 0.0031] x 1e3, k3 = [-3.3462 0.2394] x 1e3
    "3-2": np.array([[1.0493, 0.0031], [1.0493, 0.0031], [-3.3462, 0.2394]]) * 1e3,
    # section 3.4.3: K = blockdiag([-8.5493 0.1444], [-8.5493 0.1444], [-3.3235 0.0792]) x 1e3
    "3-4": np.array([[-8.5493, 0.1444], [-8.5493, 0.1444], [-3.3235, 0.0792]]) * 1e3,
    # section 3.4.4: K x 1e4, columns x1 v1 x2 v2 x3 v3
    "3-6": np.array(
        [
            [-1.1197, 0.0023, 1.0963, 0.0013, -0.4752, -0.0015],
            [0.5523, -0.0003, -1.7142, 0.0042, 1.1562, 0.0077],
            [1.5672, 0.0023, -0.0123, 0.0004, -1.1863, 0.0051],
        ]
    )
    * 1e4,
}
_SECTION = {"3-2": "3.4.1", "3-4": "3.4.3", "3-6": "3.4.4"}


def _check(subs: Sequence[SubsystemModel], alg: str) -> None:
    if len(subs) != 3 or any(s.n != 2 or s.m != 1 for s in subs):
        raise ConfigError(
            f"Algorithm {alg}-printed: the gains of section {_SECTION[alg]} are for the 3-floor "
            f"building (3 subsystems of 2 states, 1 input); got {len(subs)} subsystem(s) of sizes "
            f"{[(s.n, s.m) for s in subs]}"
        )


def _block(alg: str, subsystems: Sequence[SubsystemModel]) -> list[DesignResult]:
    subs = list(subsystems)
    _check(subs, alg)
    out = []
    for i, s in enumerate(subs):
        k = PRINTED[alg][i : i + 1]
        out.append(
            DesignResult(
                algorithm=f"{alg}-printed",
                subsystem=s.name,
                gains={"k": k},
                status="printed",
                closed_loop_eigs=np.linalg.eigvals(s.A + s.B @ k),
                info={"source": f"thesis section {_SECTION[alg]}", "readings": ("R3.7", "R3.11")},
            )
        )
    return out


def printed_3_2(subsystems: Sequence[SubsystemModel]) -> list[DesignResult]:
    """The Algorithm 3-2 gains printed in section 3.4.1 (not a design; reading R3.11)."""
    return _block("3-2", subsystems)


def printed_3_4(subsystems: Sequence[SubsystemModel]) -> list[DesignResult]:
    """The one-shot Algorithm 3-4 gains printed in section 3.4.3 (not a design; reading R3.11)."""
    return _block("3-4", subsystems)


def printed_3_6(model: InterconnectedModel) -> list[DesignResult]:
    """The overlapping Algorithm 3-6 gain printed in section 3.4.4 (not a design; reading R3.11).

    Needs the known interconnections (as Algorithm 3-6): each floor's controller
    gets its row of ``K`` over all six states (``info["K_row"]``).
    """
    if not isinstance(model, InterconnectedModel):
        raise ConfigError("Algorithm 3-6-printed needs an InterconnectedModel (known interconnections)")
    subs = list(model.subsystems)
    _check(subs, "3-6")
    K = PRINTED["3-6"]
    eig = np.linalg.eigvals(model.full_A() + model.full_B() @ K)
    out = []
    for i, s in enumerate(subs):
        k_i = K[i : i + 1, 2 * i : 2 * i + 2]
        out.append(
            DesignResult(
                algorithm="3-6-printed",
                subsystem=s.name,
                gains={"k": k_i},
                status="printed",
                closed_loop_eigs=np.linalg.eigvals(s.A + s.B @ k_i),
                info={
                    "source": "thesis section 3.4.4",
                    "readings": ("R3.7", "R3.11"),
                    "K": K,
                    "K_row": K[i : i + 1, :],
                    "closed_loop_eigs_full": eig,
                },
            )
        )
    return out


ALGORITHMS: dict[str, Callable[..., list[DesignResult]]] = {
    "3-2-printed": printed_3_2,
    "3-4-printed": printed_3_4,
    "3-6-printed": printed_3_6,
}
