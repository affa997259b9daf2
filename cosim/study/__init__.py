"""Research on the L1 controller: the tracking study that writes docs/tracking-study.md
(tracking), its Gamma x K grid (grid), its runs (runs), the small closed loop for Python controllers
(loops), the remedies tried (remedies), the robustness scenarios (robustness), the ablation of
variant 5 (gain_ablation), the bench-sensing study (bench_sensing), the bench-adaptive default's
section (bench_adaptive, its dry-friction part bench_friction, the runs both take from
default_runs), the searches for dry friction (friction_search: the default retuned, the fixed law),
the upper bound for friction compensation (friction_oracle), the friction learned from bench
signals (friction_learned), what each stop costs (friction_stops), the retune switched in by an
ideal friction detector (friction_switch) and a law that damps the Stribeck pole (friction_damping).

Nothing in cosim imports this package but the command line."""
