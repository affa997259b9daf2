"""Many closed loops: RunSpec / simulate / run_grid (runs), grid and random axes (grid), the
result table and plot (report), the process pool and Dask execution with instance reuse
(parallel), and the `cosim sweep` command (command)."""
from l1_pneumatic_cosim.sweep.grid import (PERTURBATION_CHOICES, TRAJECTORY_CHOICES, GridAxis, RandomAxis, check_parameters,
                              expand, parse_grid, parse_random, parse_value, sweep_specs)
from l1_pneumatic_cosim.sweep.report import RESULT_FIELDS, plot_summary, read_csv_table, table_fields, write_csv, write_table
from l1_pneumatic_cosim.sweep.runs import RunSpec, SweepError, check_spec, result_row, run_grid, simulate

__all__ = ["PERTURBATION_CHOICES", "TRAJECTORY_CHOICES", "GridAxis", "RandomAxis", "check_parameters", "expand",
           "parse_grid", "parse_random", "parse_value", "sweep_specs", "RESULT_FIELDS", "plot_summary",
           "read_csv_table", "table_fields", "write_csv", "write_table", "RunSpec", "SweepError", "check_spec",
           "result_row", "run_grid", "simulate"]
