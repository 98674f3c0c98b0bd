"""The trajectory optimisers by name (``planner.optimizer``), each behind the one call of
``pets.planners.Optimizer``. A new optimiser is a module with such a function and a line here."""

from pets.mppi import mppi_plan
from pets.planners import Optimizer, cem_plan, icem_plan

OPTIMIZERS: dict[str, Optimizer] = {
    "cem": cem_plan,
    "icem": icem_plan,
    "mppi": mppi_plan,
}
