"""Type stubs of the compiled module (units in every name; current > 0 charges)."""

from typing import Any, Dict, List, Optional, Tuple

class Parameters:
    @staticmethod
    def vtc5a() -> "Parameters": ...
    @staticmethod
    def from_toml(path: str) -> "Parameters": ...
    @staticmethod
    def from_toml_str(text: str) -> "Parameters": ...
    @staticmethod
    def from_pybamm_json(path: str) -> "Parameters": ...
    @staticmethod
    def from_pybamm_json_str(text: str) -> "Parameters": ...
    @staticmethod
    def from_bpx(path: str) -> "Parameters":
        """A BPX file (JSON, v0.x/v1.x, SPMe/DFN content); ``ValueError`` names the BPX field."""
    @staticmethod
    def from_bpx_str(text: str) -> "Parameters": ...
    def to_bpx(self) -> str:
        """BPX v1.1 JSON; what BPX has no field for is under ``User-defined`` ("fastcharge: …")."""
    def to_toml(self) -> str: ...
    def get(self, field: str) -> Any:
        """Value at a dotted path, e.g. ``"negative.thickness_m"``."""
    def set(self, field: str, value: float) -> None:
        """Sets a numeric field and re-validates (``ValueError`` names field, value, range)."""
    def fields(self) -> List[str]: ...
    @property
    def usable_capacity_ah(self) -> float: ...
    @property
    def side_reactions(self) -> str:
        """``"none"``, ``"sei"``, ``"plating"`` or ``"sei,plating"`` (settable)."""
    @side_reactions.setter
    def side_reactions(self, value: str) -> None: ...
    @property
    def side_potential(self) -> str:
        """``"distributed"``, ``"x_average"`` or ``"separator"`` (settable)."""
    @side_potential.setter
    def side_potential(self, value: str) -> None: ...

class Cell:
    def __init__(
        self,
        parameters: Optional[Parameters] = None,
        grid: str = "converged",
        soc: float = 0.1,
        ambient_c: float = 20.0,
        thermal: str = "two_node",
        method: str = "adaptive",
        rtol: float = 1e-4,
    ) -> None: ...
    def step(
        self,
        current_a: float,
        r_out_k_per_w: Optional[float] = None,
        dt_s: float = 1.0,
        ambient_c: Optional[float] = None,
    ) -> Dict[str, float]:
        """Inputs and outputs at the end of the step: the ``input`` and ``output`` columns
        of ``COLUMNS`` (below), SI units. A cell's ``capacity_loss_*`` count from its state's
        start of life (the initial SEI thickness, no plated lithium): for a new cell that is
        its creation; after ``set_state`` they continue the restored state's."""
    def outputs(self) -> Dict[str, float]: ...
    def state(self) -> Dict[str, Any]: ...
    def set_state(self, state: Dict[str, Any]) -> None: ...
    @property
    def time_s(self) -> float: ...
    @property
    def n_states(self) -> int: ...
    @property
    def capacity_ah(self) -> float: ...

#: The one table of output columns: (name, unit, meaning, group); group "input" and "output"
#: columns are in every result and each Cell.step dict, "controller" ones in closed-loop runs.
COLUMNS: Tuple[Tuple[str, str, str, str], ...]
# BEGIN COLUMNS (written from fastcharge::columns::COLUMNS; a test compares)
#   time_s [s] (input): time since the start of the run
#   current_a [A] (input): current applied over the interval that ends here (> 0 charges)
#   voltage_v [V] (output): terminal voltage
#   anode_potential_v [V] (output): anode potential vs Li/Li+ (paper eq. 1); below 0 V lithium plates
#   core_temperature_k [K] (output): core temperature
#   surface_temperature_k [K] (output): surface temperature
#   soc [1] (output): state of charge (fraction)
#   r_out_k_per_w [K/W] (input): outer thermal resistance applied over the interval
#   heat_w [W] (output): heat generation (paper eq. 4, plus reversible heat)
#   ocv_v [V] (output): open-circuit voltage at the core temperature
#   anode_potential_separator_v [V] (output): anode potential vs Li/Li+ at the negative electrode's separator interface, where it is lowest (the SPMe's potential profile)
#   capacity_loss_sei_ah [Ah] (output): lithium lost to SEI growth since the run's start (0 without SEI)
#   capacity_loss_plating_ah [Ah] (output): lithium lost to plating (plated + dead) since the run's start (0 without plating; negative where lithium plated before the run strips back)
#   plated_lithium_ah [Ah] (output): reversibly plated lithium on the anode now (it may strip back)
#   controller_ms [ms] (controller): wall time of the controller call that chose this interval's inputs
#   qp_solves [1] (controller): QPs the controller solved for this interval (MPC SQP iterations)
#   softened [1] (controller): 1 when an output constraint needed its slack
#   fallback [1] (controller): 1 when the optimiser failed and the safe fallback action was applied
#   unchecked_warm_start [1] (controller): 1 when the MPC applied its warm start without an accepted improvement (line search failed at the first iteration)
#   measured_voltage_v [V] (estimator): terminal voltage as the voltage sensor read it (noise, bias, quantisation, hold)
#   measured_surface_temperature_k [K] (estimator): surface temperature as its sensor read it
#   measured_current_a [A] (estimator): current over the interval that ends here as the current sensor read it
#   estimated_soc [1] (estimator): state of charge the estimator believes (fraction; the charge stops on it)
#   estimated_anode_potential_v [V] (estimator): anode potential (x-average) the estimator believes
#   estimated_anode_potential_std_v [V] (estimator): one standard deviation of the estimated anode potential (0 for the open-loop estimator)
#   estimated_core_temperature_k [K] (estimator): core temperature the estimator believes
#   estimated_core_temperature_std_k [K] (estimator): one standard deviation of the estimated core temperature (0 for the open-loop estimator)
#   estimator_ms [ms] (estimator): wall time of the estimator's update at this instant
# END COLUMNS

# columns are little-endian float64 bytes (see fastcharge.Result)
def _simulate(**kwargs: Any) -> Dict[str, Any]: ...
def _charge(controller: str, **kwargs: Any) -> Dict[str, Any]: ...
def _cycle(controller: str = ..., **kwargs: Any) -> Dict[str, Any]: ...
def _montecarlo_default_spec() -> str: ...
def _montecarlo_run(
    spec_json: str,
    indices: List[int],
    parameters: Optional[Parameters] = ...,
    threads: Optional[int] = ...,
) -> str: ...
def _montecarlo_summary(
    spec_json: str, samples_csv_texts: List[str], parameters: Optional[Parameters] = ...
) -> Tuple[str, str, str]: ...
def _fit(
    data: List[str],
    params: str,
    parameters: Optional[Parameters] = ...,
    train_every: int = ...,
    voltage_weight_per_mv: float = ...,
    temperature_weight_per_k: float = ...,
    from_s: float = ...,
    max_evaluations: int = ...,
    grid: str = ...,
    surface: str = ...,
    chamber_by_temperature: bool = ...,
) -> Tuple[str, Parameters]: ...
def _experiment_check(steps: List[str]) -> int: ...
def _bdf_columns(
    time_s: List[float], current_a: List[float], voltage_v: List[float], surface_temperature_k: List[float]
) -> List[Tuple[str, List[float]]]: ...
