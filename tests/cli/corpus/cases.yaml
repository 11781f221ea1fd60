# The fuzz corpus of issue 16: malformed inputs to every command, each with the exit code it must
# give and the names (file, key or option) its one-line error must contain. Placeholders in argv:
#   {C} this folder, {P} the project's problems/ folder, {T} a fresh temporary folder,
#   {V} a copy of the shipped vehicle with `vehicle_patch` applied, {D} a generated data CSV with
#   the `data` mutation applied (see tests/cli/corpus.py), {B} a generated bench CSV,
#   {R} ../shared/real (real logs; cases using it are skipped where it is missing).
# `user_files` are created in {T} before the run (the user's own files: they must survive);
# `kind` is the input family (the issue's list). Run them all: python3 tests/cli/cli_corpus.py
# (add --against /work/main to measure another checkout).

# --- YAML parsing (maneuver, simulate, linearize) -------------------------------------------------
- {id: yaml_random_bytes_sim, kind: yaml, argv: [simulate, "{C}/random.bin", --out, "{T}/o"], exit: 2, names: [random.bin]}
- {id: yaml_random_bytes_solve, kind: yaml, argv: [solve, "{C}/random.bin", --out, "{T}/o"], exit: 2, names: [random.bin]}
- {id: yaml_random_bytes_linearize, kind: yaml, argv: [linearize, "{C}/random.bin", --out, "{T}/o"], exit: 2, names: [random.bin]}
- {id: yaml_alias_bomb, kind: yaml, argv: [simulate, "{C}/alias_bomb.yaml", --out, "{T}/o"], exit: 2, names: [alias_bomb.yaml, alias]}
- {id: yaml_alias_bomb_solve, kind: yaml, argv: [solve, "{C}/alias_bomb.yaml", --out, "{T}/o"], exit: 2, names: [alias_bomb.yaml, alias]}
- {id: yaml_recursive_alias, kind: yaml, argv: [simulate, "{C}/recursive_alias.yaml", --out, "{T}/o"], exit: 2, names: [recursive_alias.yaml, alias]}
- {id: yaml_python_tag, kind: yaml, argv: [simulate, "{C}/tag_python.yaml", --out, "{T}/o"], exit: 2, names: [tag_python.yaml, tag]}
- {id: yaml_custom_tag, kind: yaml, argv: [simulate, "{C}/tag_custom.yaml", --out, "{T}/o"], exit: 2, names: ["tag_custom.yaml:2", tag]}
- {id: yaml_custom_tag_linearize, kind: yaml, argv: [linearize, "{C}/tag_custom.yaml", --out, "{T}/o"], exit: 2, names: [tag_custom.yaml, tag]}
- {id: yaml_deep_nesting, kind: yaml, argv: [solve, "{C}/deep_nesting.yaml", --out, "{T}/o"], exit: 2, names: [deep_nesting.yaml]}
- {id: yaml_missing_file, kind: yaml, argv: [simulate, "{T}/nope.yaml", --out, "{T}/o"], exit: 2, names: [nope.yaml]}
- {id: yaml_folder, kind: yaml, argv: [simulate, "{C}", --out, "{T}/o"], exit: 2, names: [corpus]}
- {id: ctrl_nan_duration, kind: yaml, argv: [linearize, "{C}/ctrl_nan_duration.yaml", --out, "{T}/o"], exit: 2, names: ["ctrl_nan_duration.yaml:6", closed_loop.duration]}
- {id: ctrl_unknown_key, kind: yaml, argv: [linearize, "{C}/ctrl_unknown_key.yaml", --out, "{T}/o"], exit: 2, names: ["ctrl_unknown_key.yaml:4", trim.depht]}

# --- simulate ---------------------------------------------------------------------------------------
- {id: sim_nan_omega, kind: simulate, argv: [simulate, "{C}/sim_nan_omega.yaml", --out, "{T}/o"], exit: 2, names: ["sim_nan_omega.yaml:5", "controls[0].omega"]}
- {id: sim_huge_omega, kind: simulate, argv: [simulate, "{C}/sim_huge_omega.yaml", --out, "{T}/o"], exit: 2, names: ["sim_huge_omega.yaml:5", "controls[0].omega"]}
- {id: sim_rpm_omega, kind: simulate, argv: [simulate, "{C}/sim_rpm_omega.yaml", --out, "{T}/o"], exit: 2, names: [sim_rpm_omega.yaml, "controls[0].omega"]}
- {id: sim_inf_duration, kind: simulate, argv: [simulate, "{C}/sim_inf_duration.yaml", --out, "{T}/o"], exit: 2, names: ["sim_inf_duration.yaml:2", duration]}
- {id: sim_tiny_sample_time, kind: simulate, argv: [simulate, "{C}/sim_tiny_sample_time.yaml", --out, "{T}/o"], exit: 2, names: [sim_tiny_sample_time.yaml, sample_time]}
- {id: sim_nan_attitude, kind: simulate, argv: [simulate, "{C}/sim_nan_attitude.yaml", --out, "{T}/o"], exit: 2, names: [sim_nan_attitude.yaml, initial.attitude_deg]}
- {id: sim_passwd_vehicle, kind: vehicle, argv: [simulate, "{C}/sim_passwd_vehicle.yaml", --out, "{T}/o"], exit: 2, names: [/etc/passwd], forbid: ["root:", "/bin/"]}
- {id: sim_binary_vehicle, kind: vehicle, argv: [simulate, "{C}/sim_binary_vehicle.yaml", --out, "{T}/o"], exit: 2, names: [random.bin]}

# --- --set overrides on a maneuver -------------------------------------------------------------------
- {id: set_unknown_ipopt_option, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, solver.ipopt.max_itr=5], exit: 2, names: [water_exit.yaml, solver.ipopt, max_iter]}
- {id: set_negative_max_iter, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, solver.ipopt.max_iter=-5], exit: 2, names: [water_exit.yaml, solver.ipopt, max_iter]}
- {id: set_text_max_iter, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, solver.ipopt.max_iter=abc], exit: 2, names: [water_exit.yaml, max_iter]}
- {id: set_bad_linear_solver, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, solver.ipopt.linear_solver=ma99], exit: 2, names: [water_exit.yaml, linear_solver]}
- {id: set_mangled_key_path, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, phases.breach.duraton.min=0.2], exit: 2, names: [water_exit.yaml, duraton, duration]}
- {id: set_mangled_root_key, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, transcripton.intervals=10], exit: 2, names: [water_exit.yaml, transcripton, transcription]}
- {id: set_no_equals, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, solver.ipopt.max_iter], exit: 2, names: [water_exit.yaml, --set]}
- {id: set_inf_fixed_duration, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, phases.breach.duration=.inf], exit: 2, names: [water_exit.yaml, "phases[1].duration"]}
- {id: set_nan_tilt_target, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, "phases.breach.tilt_target_deg=[.nan,0,0,0]"], exit: 2, names: [water_exit.yaml, tilt_target_deg]}
- {id: set_tilt_target_beyond_180, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, "phases.breach.tilt_target_deg=[200,0,0,0]"], exit: 2, names: [water_exit.yaml, tilt_target_deg]}
- {id: set_nan_guess_depth, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, "phases.breach.guess.depth=[.nan,0.0]"], exit: 2, names: [water_exit.yaml, guess.depth]}
- {id: set_negative_guess_omega, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, phases.submerged.guess.omega=-5], exit: 2, names: [water_exit.yaml, guess.omega]}
- {id: set_python_tag_value, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, "name=!!python/name:os.system"], exit: 2, names: [water_exit.yaml]}
- {id: set_vehicle_passwd, kind: vehicle, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, vehicle=/etc/passwd], exit: 2, names: [/etc/passwd], forbid: ["root:", "/bin/"]}
- {id: set_intervals_zero, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, transcription.intervals=0], exit: 2, names: [water_exit.yaml, transcription.intervals]}
- {id: set_unknown_fatrop_option, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --solver, fatrop, --set, solver.fatrop.bogus_option=1], exit: 2, names: [water_exit.yaml, solver.fatrop, bogus_option]}
- {id: set_bad_fatrop_layout, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --solver, fatrop, --set, solver.fatrop.layout=dense], exit: 2, names: [water_exit.yaml, solver.fatrop, layout]}
- {id: set_bad_guess_library, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, solver.guess_library=maybe], exit: 2, names: [water_exit.yaml, solver.guess_library]}
- {id: set_air_rotor_below_hover, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, phases.airborne.omega_max=400], exit: 2, names: ["water_exit.yaml:", "phases[2].omega_max", "599.7 rad/s"]}
- {id: set_tilt_range_no_underwater_hover, kind: set, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --set, phases.submerged.tilt_max_deg=60, --set, phases.submerged.tilt_min_deg=-60], exit: 2, names: ["water_exit.yaml:", "phases[0].tilt_max_deg", "level"]}

# --- vehicle files ------------------------------------------------------------------------------------
- {id: vehicle_tiny_mass, kind: vehicle, vehicle_patch: {rigid_body.mass.value: 1.0e-12}, argv: [synth, --vehicle, "{V}", --out, "{T}/d.csv"], exit: 2, names: [vehicle.yaml, rigid_body.mass]}
- {id: vehicle_bool_spins, kind: vehicle, vehicle_patch: {thrusters.spin.value: [true, true, true, true]}, argv: [synth, --vehicle, "{V}", --out, "{T}/d.csv"], exit: 2, names: [vehicle.yaml, thrusters.spin]}
- {id: vehicle_nan_mass, kind: vehicle, vehicle_patch: {rigid_body.mass.value: .nan}, argv: [evaluate, "{D}", --vehicle, "{V}", --out, "{T}/o"], data: ok, exit: 2, names: [vehicle.yaml, rigid_body.mass]}
- {id: vehicle_random_bytes, kind: vehicle, argv: [synth, --vehicle, "{C}/random.bin", --out, "{T}/d.csv"], exit: 2, names: [random.bin]}
- {id: vehicle_passwd, kind: vehicle, argv: [evaluate, "{D}", --vehicle, /etc/passwd, --out, "{T}/o"], data: ok, exit: 2, names: [/etc/passwd], forbid: ["root:", "/bin/"]}

# --- identification data (evaluate / identify) ------------------------------------------------------
- {id: data_random_bytes, kind: data, argv: [evaluate, "{C}/random.bin", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [random.bin]}
- {id: data_ulog_as_csv, kind: data, argv: [identify, "{R}/sample_log_small.ulg.csv", --out, "{T}/o"], needs_real: true, copy_real: {sample_log_small.ulg: sample_log_small.ulg.csv}, exit: 2, names: [sample_log_small.ulg.csv]}
- {id: data_text_as_ulog, kind: data, argv: [identify, "{C}/text.ulg", --out, "{T}/o"], exit: 2, names: [text.ulg]}
- {id: data_bench_csv_to_identify, kind: data, bench: ok, argv: [identify, "{B}", --out, "{T}/o"], exit: 2, names: [bench.csv, fit-thruster]}
- {id: data_rcbench_to_evaluate, kind: data, needs_real: true, argv: [evaluate, "{R}/rcbench_T7056_2019-11-05.csv", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [rcbench_T7056_2019-11-05.csv, fit-thruster]}
- {id: data_log_calibration_beyond_gear, kind: data, needs_real: true, argv: [evaluate, "{R}/small.BIN", --fixed-tilt-deg, "0", --omega-max, "1000", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [small.BIN, --omega-max]}
- {id: data_random_as_ulog, kind: data, copy_corpus: {random.bin: random.ulg}, argv: [evaluate, "{T}/random.ulg", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [random.ulg]}
- {id: data_rpm_under_rad_s, kind: data, data: rpm, argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [data.csv, omega_]}
- {id: data_time_in_ms, kind: data, data: ms, argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [data.csv, t]}
- {id: data_time_1khz_in_ms, kind: data, data: slow_clock, argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [data.csv, t]}
- {id: data_stuck_depth, kind: data, data: stuck_z, argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [data.csv, z]}
- {id: data_time_backwards, kind: data, data: backwards, argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [data.csv, t]}
- {id: data_nan_cell, kind: data, data: nan, argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [data.csv, phi]}
- {id: data_deg_attitude, kind: data, data: degrees, argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [data.csv, phi]}
- {id: identify_fit_rate_zero, kind: data, data: ok, argv: [identify, "{D}", --out, "{T}/o", --fit-rate, "0"], exit: 2, names: [--fit-rate]}
- {id: identify_fit_rate_negative, kind: data, data: ok, argv: [identify, "{D}", --out, "{T}/o", --fit-rate, "-5"], exit: 2, names: [--fit-rate]}
- {id: evaluate_horizon_negative, kind: data, data: ok, argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o", --horizon, "-1"], exit: 2, names: [--horizon]}
- {id: evaluate_horizon_zero, kind: data, data: ok, argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o", --horizon, "0"], exit: 2, names: [--horizon]}
- {id: identify_holdout_one, kind: data, data: ok, argv: [identify, "{D}", --out, "{T}/o", --holdout, "1.5"], exit: 2, names: [--holdout]}

# --- bench CSV (fit-thruster) -------------------------------------------------------------------------
- {id: bench_random_bytes, kind: bench, argv: [fit-thruster, "{C}/random.bin", --medium, water, --out, "{T}/o"], exit: 2, names: [random.bin]}
- {id: bench_nan_thrust, kind: bench, bench: nan, argv: [fit-thruster, "{B}", --medium, water, --out, "{T}/o"], exit: 2, names: [bench.csv, thrust]}
- {id: bench_time_backwards, kind: bench, bench: backwards, argv: [fit-thruster, "{B}", --medium, water, --out, "{T}/o"], exit: 2, names: [bench.csv, t]}
- {id: bench_bad_sign, kind: bench, bench: ok, argv: [fit-thruster, "{B}", --medium, water, --out, "{T}/o", --thrust-sign, "2"], exit: 2, names: [--thrust-sign]}

# --- synth arguments ----------------------------------------------------------------------------------
- {id: synth_negative_duration, kind: synth, argv: [synth, --out, "{T}/d.csv", --duration, "-5"], exit: 2, names: [--duration]}
- {id: synth_zero_duration, kind: synth, argv: [synth, --out, "{T}/d.csv", --duration, "0"], exit: 2, names: [--duration]}
- {id: synth_nan_duration, kind: synth, argv: [synth, --out, "{T}/d.csv", --duration, nan], exit: 2, names: [--duration]}
- {id: synth_huge_duration, kind: synth, argv: [synth, --out, "{T}/d.csv", --duration, "1e9"], exit: 2, names: [--duration]}
- {id: synth_zero_rate, kind: synth, argv: [synth, --out, "{T}/d.csv", --rate, "0"], exit: 2, names: [--rate]}
- {id: synth_negative_seed, kind: synth, argv: [synth, --out, "{T}/d.csv", --seed, "-1"], exit: 2, names: [--seed]}
- {id: synth_negative_noise, kind: synth, argv: [synth, --out, "{T}/d.csv", --noise, "-1"], exit: 2, names: [--noise]}
- {id: synth_memory_budget, kind: synth, argv: [synth, --out, "{T}/d.csv", --duration, "3600", --rate, "10000"], exit: 2, names: [--duration, GiB]}
- {id: synth_unknown_effect, kind: synth, argv: [synth, --out, "{T}/d.csv", --effect, currnet], exit: 2, names: [currnet]}
- {id: synth_existing_truth, kind: out, user_files: [d.csv.truth.json], argv: [synth, --out, "{T}/d.csv"], exit: 2, names: [d.csv.truth.json, --force]}
- {id: synth_existing_data, kind: out, user_files: [d.csv], argv: [synth, --out, "{T}/d.csv"], exit: 2, names: [d.csv, --force]}
- {id: synth_out_below_file, kind: out, user_files: [f], argv: [synth, --out, "{T}/f/d.csv"], exit: 2, names: [--out]}

# --- --out targets ------------------------------------------------------------------------------------
- {id: out_simulate_existing_results, kind: out, user_files: [o/summary.json, o/simulation.csv], argv: [simulate, "{P}/simulate_float.yaml", --out, "{T}/o"], exit: 2, names: [simulation.csv, --force]}
- {id: out_solve_existing_results, kind: out, user_files: [o/trajectory.csv], argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o"], exit: 2, names: [trajectory.csv, --force]}
- {id: out_linearize_existing_results, kind: out, user_files: [o/lqr.json], argv: [linearize, "{P}/hover_underwater.yaml", --out, "{T}/o"], exit: 2, names: [lqr.json, --force]}
- {id: out_evaluate_existing_results, kind: out, data: ok, user_files: [o/errors.csv], argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [errors.csv, --force]}
- {id: out_identify_existing_results, kind: out, data: ok, user_files: [o/report.md], argv: [identify, "{D}", --out, "{T}/o"], exit: 2, names: [report.md, --force]}
- {id: out_fit_thruster_existing_results, kind: out, bench: ok, user_files: [o/fit.json], argv: [fit-thruster, "{B}", --medium, water, --out, "{T}/o"], exit: 2, names: [fit.json, --force]}
- {id: out_simulate_is_file, kind: out, user_files: [o], argv: [simulate, "{P}/simulate_float.yaml", --out, "{T}/o"], exit: 2, names: [--out]}
- {id: out_linearize_is_file, kind: out, user_files: [o], argv: [linearize, "{P}/hover_underwater.yaml", --out, "{T}/o"], exit: 2, names: [--out]}
- {id: out_evaluate_is_file, kind: out, data: ok, user_files: [o], argv: [evaluate, "{D}", --vehicle, "{P}/vehicles/tjff.yaml", --out, "{T}/o"], exit: 2, names: [--out]}
- {id: out_identify_is_file, kind: out, data: ok, user_files: [o], argv: [identify, "{D}", --out, "{T}/o"], exit: 2, names: [--out]}
- {id: out_solve_is_file, kind: out, user_files: [o], argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o"], exit: 2, names: [--out]}
- {id: out_simulate_below_file, kind: out, user_files: [f], argv: [simulate, "{P}/simulate_float.yaml", --out, "{T}/f/o"], exit: 2, names: [--out]}
- {id: out_solve_below_file, kind: out, user_files: [f], argv: [solve, "{P}/water_exit.yaml", --out, "{T}/f/o"], exit: 2, names: [--out]}
- {id: out_identify_below_file, kind: out, data: ok, user_files: [f], argv: [identify, "{D}", --out, "{T}/f/o"], exit: 2, names: [--out]}

# --- warm-start files ---------------------------------------------------------------------------------
- {id: warm_random_bytes, kind: warm, copy_corpus: {random.bin: w.npz}, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --warm-start, "{T}/w.npz"], exit: 2, names: [w.npz]}
- {id: warm_missing_array, kind: warm, warm: missing_array, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --warm-start, "{T}/w.npz"], exit: 2, names: [w.npz]}
- {id: warm_one_phase_for_three, kind: warm, warm: one_phase, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --warm-start, "{T}/w.npz"], exit: 2, names: [w.npz, phase]}
- {id: warm_missing_file, kind: warm, argv: [solve, "{P}/water_exit.yaml", --out, "{T}/o", --warm-start, "{T}/none.npz"], exit: 2, names: [none.npz]}

# --- arguments ------------------------------------------------------------------------------------------
- {id: arg_unknown_command, kind: args, argv: [slove, x.yaml], exit: 2, names: [slove]}
- {id: arg_missing_out, kind: args, argv: [simulate, "{P}/simulate_float.yaml"], exit: 2, names: [--out]}
- {id: arg_bad_time_budget, kind: args, argv: [simulate, "{P}/simulate_float.yaml", --out, "{T}/o", --time-budget, "-1"], exit: 2, names: [--time-budget]}
