"""The trajectory optimisers by name (``planner.optimizer``), each behind the one call of
``pets.planning.cem.Optimizer``. A new optimiser is a module with such a function and a line here."""

from pets.planning.cem import Optimizer, cem_plan, icem_plan
from pets.planning.mppi import mppi_plan

OPTIMIZERS: dict[str, Optimizer] = {
    "cem": cem_plan,
    "icem": icem_plan,
    "mppi": mppi_plan,
}
