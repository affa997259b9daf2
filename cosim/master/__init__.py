"""The co-simulation master: FMUs loaded with fmpy (instance; what differs between FMI 2.0 and
3.0 in fmi_versions), the call order from their ModelStructure (ordering), the fixed-step
master (cosimulation), Model Exchange FMUs integrated by the master (model_exchange) and its
optional C stepping kernel (kernel/)."""
from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.master.cosimulation import KERNEL_ENV_VAR, KERNELS, TIME_RTOL, CoSimulation, RunInfo, Signal
from l1_pneumatic_cosim.master.kernel import KernelWarning
from l1_pneumatic_cosim.master.instance import STATUS_NAMES, FMUDescription, FMUInstance, Variable
from l1_pneumatic_cosim.master.model_exchange import ME_INTEGRATORS, ModelExchange
from l1_pneumatic_cosim.master.ordering import AlgebraicLoopError, Batch, evaluation_order

__all__ = ["CosimError", "CoSimulation", "RunInfo", "Signal", "KernelWarning", "KERNELS", "KERNEL_ENV_VAR",
           "TIME_RTOL", "STATUS_NAMES", "FMUDescription", "FMUInstance", "Variable", "AlgebraicLoopError",
           "Batch", "evaluation_order", "ModelExchange", "ME_INTEGRATORS"]
