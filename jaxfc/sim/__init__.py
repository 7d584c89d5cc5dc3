"""The engine: the system protocol, the frame-by-frame simulation with its solvers and
gradient modes, metrics and status checks, tables over time, and small linear algebra.

Nothing here knows a vehicle: every layer above builds on it."""

from ._system import AbstractSystem as AbstractSystem
from ._system import AbstractWrappedSystem as AbstractWrappedSystem
from ._system import first_failure as first_failure
from ._system import integral_metrics as integral_metrics
from ._system import LIMIT_TOLERANCE as LIMIT_TOLERANCE
from ._system import Metric as Metric
from ._system import METRIC_KINDS as METRIC_KINDS
from ._system import NON_FINITE as NON_FINITE
from ._system import peak_metrics as peak_metrics
from ._system import Status as Status
from ._system import StatusCheck as StatusCheck
from ._simulate import BatchedSystem as BatchedSystem
from ._simulate import FixedStepRK as FixedStepRK
from ._simulate import frame_counts as frame_counts
from ._simulate import GRADIENT_MODES as GRADIENT_MODES
from ._simulate import nearest_divisor as nearest_divisor
from ._simulate import RunningPeaks as RunningPeaks
from ._simulate import simulate as simulate
from ._simulate import SimulationResult as SimulationResult
from ._simulate import SOLVERS as SOLVERS
from ._schedule import check_table as check_table
from ._schedule import Schedule as Schedule
from ._linalg import dot as dot
from ._linalg import is_hurwitz as is_hurwitz
from ._linalg import matmul as matmul
from ._linalg import matvec as matvec
from ._linalg import ordered_sum as ordered_sum
from ._linalg import quadratic as quadratic
from ._linalg import solve_lyapunov as solve_lyapunov
from ._linalg import solve_small as solve_small
from ._linalg import vecmat as vecmat
