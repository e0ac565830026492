"""Mutation check: apply one deliberate bug at a time, run the test meant to catch it.

Each entry is (name, file, original text, broken text, tests). The file is restored after
each run, whatever happens. ``CAUGHT`` means a test failed against the broken code, as
they must; ``ERROR`` (tests that could not run: a fixture or collection error) counts as
not caught. Run from the repository root with the venv's python:

    .venv/bin/python scripts/check_mutants.py [NAME-SUBSTRING ...]   # or --list

Exit status 1 when any mutant is missed.
"""

import os
from pathlib import Path
import subprocess
import sys
import time


M = [
    (
        'held-out gate off',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '    cv_ok = cv_better and cv_consistent',
        '    cv_ok = True',
        [
            'test/core/test_diagnosis.py'
            '::test_held_out_gate_refuses_strong_evidence_that_predicts_left_out_data_worse'
        ],
    ),
    (
        'bag default QoS reliable',
        'tissue_sim_ros/core/io/bag_write.py',
        'DEFAULT_QOS_YAML = qos_yaml(2)',
        'DEFAULT_QOS_YAML = qos_yaml(1)',
        ['test/core/test_bags.py'],
    ),
    (
        'replay ignores its tolerance',
        'tissue_sim_ros/core/io/replay.py',
        '        bad = np.flatnonzero(diff > self.tolerance_N)',
        '        bad = np.flatnonzero(diff > 1e-6)',
        ['test/core/test_golden_bags.py'],
    ),
    (
        'sensor_lag uses tau**2',
        'tissue_sim_ros/core/identification/effects.py',
        "    t, tau = ctx.experiment.time_s, ctx.values['tau_sensor']",
        "    t, tau = ctx.experiment.time_s, ctx.values['tau_sensor'] ** 2",
        ['test/core/test_effect_references.py'],
    ),
    (
        'setup.py installs no config',
        'setup.py',
        "(f'share/{PACKAGE}/config', glob('config/*.yaml')),",
        "(f'share/{PACKAGE}/config', []),",
        ['test/test_packaging.py'],
    ),
    (
        'setup.py entry point to a missing function',
        'setup.py',
        "'delay_node = tissue_sim_ros.nodes.delay_node:main',",
        "'delay_node = tissue_sim_ros.nodes.delay_node:run',",
        ['test/test_packaging.py'],
    ),
    (
        'handover decays two rate steps',
        'tissue_sim_ros/core/teleop/interface.py',
        'offset_N = 0.0 if abs(offset_N) <= lim else offset_N - math.copysign(lim, offset_N)',
        (
            'offset_N = 0.0 if abs(offset_N) <= 2 * lim else offset_N - math.copysign(2 * lim,'
            ' offset_N)'
        ),
        [
            'test/core/test_predictor.py'
            '::test_parameter_updates_never_move_the_force_faster_than_the_rate'
        ],
    ),
    (
        'bag reader hides read problems',
        'tissue_sim_ros/core/io/bag_read.py',
        (
            '                if msg not in self.problems:\n                   '
            ' self.problems.append(msg)\n            except Exception'
        ),
        (
            '                if False:\n                    self.problems.append(msg)\n           '
            ' except Exception'
        ),
        ['test/core/test_fuzz_readers.py::test_random_bytes_bag'],
    ),
    (
        'delay_node never finds its input type',
        'tissue_sim_ros/nodes/common/graph.py',
        '        if name == topic and types:\n            return types[0]',
        '        if False:\n            return types[0]',
        [
            'test/ros/test_readme_ros.py'
            '::test_readme_workspace_ros2_run_lines_start_the_installed_executables'
        ],
    ),
    (
        'demo skips the live loop',
        'tissue_sim_ros/demo/story.py',
        "    return importlib.util.find_spec('rclpy') is not None",
        '    return False',
        ['test/core/test_cli.py::test_demo_runs_end_to_end_and_writes_the_report'],
    ),
    (
        'layering: mechanics imports identification',
        'tissue_sim_ros/core/mechanics/presets.py',
        'from tissue_sim_ros.core.mechanics.elements import',
        (
            'from tissue_sim_ros.core.identification import effects  # noqa\nfrom'
            ' tissue_sim_ros.core.mechanics.elements import'
        ),
        ['test/core/test_layering.py'],
    ),
    (
        'spin ends on a callback exception',
        'tissue_sim_ros/nodes/common/params.py',
        '            node.callback_errors += 1\n',
        '            raise\n',
        ['test/ros/test_node_base.py'],
    ),
    (
        'exact replay ignores resets',
        'tissue_sim_ros/core/runtime/step_record.py',
        "                if a.get('reset'):",
        "                if a.get('reset') and False:",
        ['test/core/test_step_record.py'],
    ),
    (
        'exact replay ignores the recorded gain',
        'tissue_sim_ros/core/runtime/step_record.py',
        '                limits.gain = float(row[6])',
        '                limits.gain = 1.0',
        ['test/core/test_step_record.py'],
    ),
    (
        'Mooney-Rivlin-3 third term as C11',
        'tissue_sim_ros/core/mechanics/hyperelastic.py',
        '        _from_energy(lambda i1, i2, p: p[0] + 2.0 * p[2] * (i1 - 3.0),\n'
        '                     lambda i1, i2, p: p[1]), True),',
        '        _from_energy(lambda i1, i2, p: p[0] + p[2] * (i2 - 3.0),\n'
        '                     lambda i1, i2, p: p[1] + p[2] * (i1 - 3.0)), True),',
        ['test/core/test_materials.py::test_stress_is_the_derivative_of_the_strain_energy'],
    ),
    (
        'markers arrow not scaled',
        'tissue_sim_ros/nodes/common/markers.py',
        '        length = max(force_n, 0.0) * self.scale_m_per_n',
        '        length = max(force_n, 0.0) * 0.01',
        ['test/ros/test_markers.py'],
    ),
    (
        'finite-strain W2 term times lam',
        'tissue_sim_ros/core/mechanics/kernels.py',
        '    return 2.0 * (lam - 1.0 / (lam * lam)) * (w1 + w2 / lam)',
        '    return 2.0 * (lam - 1.0 / (lam * lam)) * (w1 + w2 * lam)',
        ['test/core/test_finite_strain.py'],
    ),
    (
        'finite-strain block left out of the step',
        'tissue_sim_ros/core/mechanics/kernels.py',
        '    f += hyper_total(p, x)',
        '    f += 0.0 * hyper_total(p, x)',
        ['test/core/test_finite_strain.py'],
    ),
    (
        'element law: the rate not passed to the law',
        'tissue_sim_ros/core/mechanics/kernels.py',
        '    f += user_total(p, x, v)',
        '    f += user_total(p, x, 0.0)',
        ['test/core/test_element_laws.py::test_two_laws_add_exactly_their_forces_to_the_model'],
    ),
    (
        'element law: the parameters read one slot late',
        'tissue_sim_ros/core/mechanics/element_laws.py',
        "        args = ', '.join(f'p[o + 2 + {j}]' for j in range(len(reg.parameters)))",
        "        args = ', '.join(f'p[o + 3 + {j}]' for j in range(len(reg.parameters)))",
        ['test/core/test_element_laws.py::test_two_laws_add_exactly_their_forces_to_the_model'],
    ),
    (
        'element law: no monotonicity check',
        'tissue_sim_ros/core/mechanics/element_laws.py',
        '    if np.min(drop_x) < -tol:',
        '    if False:',
        ['test/core/test_element_laws.py::test_a_malformed_law_gets_one_clear_error'],
    ),
    (
        'element law: the family cache keyed without the law source',
        'tissue_sim_ros/core/mechanics/element_laws.py',
        '            h.update(Path(inspect.getsourcefile(fn)).read_bytes())',
        '            pass',
        ['test/core/test_element_laws.py'
         '::test_an_edited_law_is_compiled_again_not_served_from_the_cache'],
    ),
    (
        'loop stages: a snapshot without the stages',
        'tissue_sim_ros/core/runtime/engines.py',
        '        return np.concatenate([self.stepper.state(), *(s.state() for s in self.stages)])',
        '        return np.concatenate([self.stepper.state(), *(s.state() * 0.0 for s in'
        ' self.stages)])',
        ['test/core/test_loop_stages.py::test_a_snapshot_restores_the_stages_with_the_tissue'],
    ),
    (
        'loop stages: the per-step form not checked against the history form',
        'tissue_sim_ros/core/identification/effect_api.py',
        '    if diff > STEP_AGREEMENT_RTOL * added + 1e-12:',
        '    if False:',
        ['test/core/test_loop_stages.py'
         '::test_a_per_step_update_that_is_not_its_history_hook_is_refused'],
    ),
    (
        'loop stages: wrappers left out of the node engine',
        'tissue_sim_ros/core/runtime/engines.py',
        '    stages = stages_for(model.name, params.values(), step_s)',
        '    stages = []',
        ['test/core/test_loop_stages.py'],
    ),
    (
        'systematic-removal gate off',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '    if significant and cv_ok and not material:',
        '    if False:',
        ['test/core/test_diagnosis.py'
         '::test_strong_bic_for_a_change_of_nothing_is_not_recommended'],
    ),
    (
        'specimen factor not applied',
        'tissue_sim_ros/core/identification/effects.py',
        "    return force_N * (1.0 if i == 0 else ctx.values[f'sscale{i + 1}'])",
        '    return force_N',
        ['test/core/test_effect_forms.py'
         '::test_specimen_factor_is_every_stiffness_and_damping_scaled'],
    ),
    (
        'second-order sensor lag is one lag',
        'tissue_sim_ros/core/identification/effects.py',
        "    return kernels.first_order_lag(t, f, tau) if ctx.form == 'second' else f",
        '    return f',
        ['test/core/test_effect_references.py'],
    ),
    (
        'mullins softening counts loadings',
        'tissue_sim_ros/core/identification/effects.py',
        "        return 1.0 - damage * ctx.cache['damage_softening'][ctx.index]",
        '        return (1.0 - damage) ** _damage_count(ctx)',
        ['test/core/test_effect_references.py'],
    ),
    (
        'held-out folds not shifted per experiment',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '        which = (np.arange(n) // block + j) % folds',
        '        which = (np.arange(n) // block) % folds',
        ['test/core/test_diagnosis_grid.py'
         '::test_held_out_folds_hold_out_every_sample_once_and_train_on_every_experiment'],
    ),
    (
        'identifiability: the base absorbs nothing',
        'tissue_sim_ros/core/identification/identifiability.py',
        '        return delta - self.jac @ coef',
        '        return delta',
        ['test/core/test_identifiability.py'
         '::test_the_linearised_absorption_agrees_with_a_full_refit_at_the_limit'],
    ),
    (
        'identifiability: scored against the noise whatever the misfit',
        'tissue_sim_ros/core/identification/identifiability.py',
        '    scale_N = max(noise_N, residual_N)',
        '    scale_N = noise_N',
        ['test/core/test_identifiability.py'
         '::test_a_misfit_larger_than_the_noise_hides_a_small_signature'],
    ),
    (
        'law selection: cancelling terms allowed',
        'tissue_sim_ros/core/identification/law_selection.py',
        '    if not v.cancellation <= MAX_CANCELLATION:',
        '    if False:',
        ['test/core/test_law_selection.py'
         '::test_a_planted_cancelling_fit_is_refused_though_its_aic_is_lowest'],
    ),
    (
        'law selection: stability on the data range only',
        'tissue_sim_ros/core/identification/law_selection.py',
        '    lam = np.linspace(1.0 - (1.0 + EXTRAPOLATION) * reach, 1.0 + EXTRAPOLATION * reach,',
        '    lam = np.linspace(1.0 - reach, 1.0 + 0.0 * reach,',
        ['test/core/test_law_selection.py'
         '::test_stability_is_the_sign_of_the_tangent_of_the_law'],
    ),
    (
        'the simpler form never kept',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '        if not (t >= CV_T_MIN or z >= CV_Z_MIN):',
        '        if False:',
        ['test/core/test_diagnosis.py'
         '::test_a_simpler_form_is_kept_unless_the_richer_one_predicts_consistently_better'],
    ),
    (
        'coarse fit not refined at full resolution',
        'tissue_sim_ros/core/identification/fitting.py',
        '        cap = REFINE_NFEV * (len(problem.free) + 1)',
        '        cap = 1',
        ['test/core/test_fitting.py'
         '::test_a_fit_of_many_samples_starts_coarse_and_ends_at_the_full_resolution_optimum'],
    ),
    (
        'held-out folds leave one experiment out',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '        which = (np.arange(n) // block + j) % folds',
        '        which = np.full(n, experiments.index(e) % folds)',
        ['test/core/test_diagnosis_grid.py'
         '::test_held_out_check_scores_the_effect_not_the_slow_base'],
    ),
    (
        'partial explanation singled out despite untested effects',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '    partial = [k for k in (untested or {}) if k in EFFECTS]',
        '    partial = []',
        ['test/core/test_diagnosis_grid.py::test_a_partial_explanation_is_not_singled_out'
         '_while_the_protocol_leaves_effects_untested'],
    ),
    (
        'a region touching by one sample counted as cleared',
        'tissue_sim_ros/core/identification/diagnosis.py',
        "            if not any(r2['t_start_s'] <= reg['t_end_s']",
        "            if not any(r2['t_start_s'] < reg['t_end_s']",
        ['test/core/test_diagnosis.py::test_a_region_is_cleared_exactly_when_no_region_of_the'
         '_candidate_overlaps_it'],
    ),
    (
        'the cheapest job handed out first',
        'tissue_sim_ros/core/identification/parallel.py',
        '    order = (sorted(range(len(items)), key=lambda i: -costs[i]) if costs is not None',
        '    order = (sorted(range(len(items)), key=lambda i: costs[i]) if costs is not None',
        ['test/core/test_parallel.py'],
    ),
    (
        "the best candidate's other forms left unrefined",
        'tissue_sim_ros/core/identification/diagnosis.py',
        '            if split_effect(e)[0] == kind or (f.bic - floor) * bic_scale'
        ' <= REFINE_BEHIND_BIC]',
        '            if (f.bic - floor) * bic_scale <= REFINE_BEHIND_BIC]',
        ['test/core/test_diagnosis.py::test_only_candidates_that_could_still_reach_the_best_are'
         '_refined'],
    ),
    (
        'the refinement gap counted without the BIC scale of coloured noise',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '            if split_effect(e)[0] == kind or (f.bic - floor) * bic_scale'
        ' <= REFINE_BEHIND_BIC]',
        '            if split_effect(e)[0] == kind or (f.bic - floor) <= REFINE_BEHIND_BIC]',
        ['test/core/test_diagnosis.py::test_only_candidates_that_could_still_reach_the_best_are'
         '_refined'],
    ),
    (
        'a refinement alone runs the coarse stage again',
        'tissue_sim_ros/core/identification/fitting.py',
        "        if stage == 'refine':\n"
        '            found, coarse_nfev, starts_log = init, 0, StartLog()',
        '        if False:\n'
        '            found, coarse_nfev, starts_log = init, 0, StartLog()',
        ['test/core/test_fitting.py::test_a_fit_in_two_calls_coarse_then_refine_is_the_fit'
         '_in_one'],
    ),
    (
        'a held-out refit far from linear not handed out first',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '    return [seconds * (n_free + 1) * (cap if start == values else 1)'
        ' for start in starts]',
        '    return [seconds * (n_free + 1) for start in starts]',
        ['test/core/test_parallel.py::test_a_held_out_refit_whose_linearised_start_was_refused'
         '_is_handed_out_first'],
    ),
    (
        'held-out consistency gate off',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '    cv_ok = cv_better and cv_consistent',
        '    cv_ok = cv_better',
        ['test/core/test_diagnosis_grid.py::test_an_inconsistent_held_out_gain_is_not_enough'],
    ),
    (
        'clock step called a stall',
        'tissue_sim_ros/nodes/tissue_force_node.py',
        '            if r.resynced_steps and clock_step_ns > CLOCK_STEP_NS:',
        '            if False:',
        ['test/ros/test_tissue_force_node.py::test_a_forward_step_of_the_system_clock_is_followed'
         '_and_named_not_called_a_stall'],
    ),
    (
        'signal handler calls into rclpy',
        'tissue_sim_ros/nodes/common/shutdown.py',
        '    _requested.set()  # nothing else: see the module docstring',
        '    _requested.set()\n    rclpy.try_shutdown()',
        ['test/ros/test_shutdown.py::test_a_signal_landing_inside_rclpy_code_does_not_deadlock'],
    ),
    (
        'a node process takes signals in every thread',
        'tissue_sim_ros/nodes/common/params.py',
        '    previous_handlers = init_with_signals_blocked(args)',
        "    previous_handlers = __import__('tissue_sim_ros.nodes.common.shutdown',"
        " fromlist=['_']).init_with_main_thread_signals(args)",
        ['test/ros/test_shutdown.py::test_a_running_node_takes_sigint_and_sigterm_in_its_main'
         '_thread_alone'],
    ),
    (
        "the EventsExecutor's timer thread started after the signals are accepted",
        'tissue_sim_ros/nodes/common/params.py',
        '    spin_resiliently(node, executor, once=True)\n',
        '',
        ['test/ros/test_shutdown.py::test_a_running_node_takes_sigint_and_sigterm_in_its_main'
         '_thread_alone'],
    ),
    (
        'refit worker closed gently',
        'tissue_sim_ros/nodes/common/worker.py',
        '            pool.terminate()',
        '            pool.close()',
        ['test/ros/test_worker.py::test_close_ends_a_running_job_at_once'],
    ),
    (
        'loop runner: an overrun shorter than a period not counted',
        'tissue_sim_ros/nodes/common/realtime.py',
        '                skipped = late // period + 1',
        '                skipped = late // period',
        ['test/ros/test_realtime.py::test_an_overrun_shorter_than_a_period_skips_exactly_one'
         '_deadline'],
    ),
    (
        'force loop: exactly publish_steps due publishes one',
        'tissue_sim_ros/core/runtime/force_loop.py',
        '        each = 0 < due <= publish_steps',
        '        each = 0 < due < publish_steps',
        ['test/core/test_force_loop.py::test_a_catch_up_of_exactly_publish_steps_reports_each'
         '_one_more_reports_one'],
    ),
    (
        'force loop: fade-in jumps back to full gain',
        'tissue_sim_ros/core/runtime/force_loop.py',
        'self.gain = max(0.0, self.gain - step) if stale else min(1.0, self.gain + step)',
        'self.gain = max(0.0, self.gain - step) if stale else 1.0',
        ['test/core/test_force_loop.py::test_the_fade_in_is_linear_over_fade_s_from_zero'],
    ),
    (
        'step record: a resync row treated as a gap',
        'tissue_sim_ros/core/runtime/step_record.py',
        '            if k != prev + 1 and not (int(row[7]) & RESYNCED):',
        '            if k != prev + 1:',
        ['test/core/test_step_record.py::test_a_stall_beyond_max_catchup_is_replayed_through_not'
         '_treated_as_a_gap'],
    ),
    (
        'release queue: not due at its release time',
        'tissue_sim_ros/core/runtime/release_queue.py',
        '        while self._heap and self._heap[0][0] <= now_s:',
        '        while self._heap and self._heap[0][0] < now_s:',
        ['test/core/test_release_queue.py'],
    ),
    (
        'kernels: finite-strain continuation constant',
        'tissue_sim_ros/core/mechanics/kernels.py',
        '        return -area * (s0 + ds * (lam - edge))',
        '        return -area * s0',
        ['test/core/test_finite_strain.py::test_beyond_the_stretch_range_the_force_continues'
         '_along_the_laws_tangent'],
    ),
    (
        'teleop-bench: a scheme run in a worker draws another seed than one run in turn',
        'tissue_sim_ros/core/teleop/bench.py',
        '    return run_scheme(scheme, cfg)',
        '    return run_scheme(scheme, replace(cfg, seed=cfg.seed + 1))',
        ['test/core/test_teleop.py::test_schemes_side_by_side_give_the_figures_of_schemes_one'
         '_after_the_other'],
    ),
    (
        "the demo: a background step's verdict dropped",
        'tissue_sim_ros/demo/background.py',
        '        run.ok &= ok',
        '        run.ok &= True',
        ['test/core/test_demo_background.py'],
    ),
    (
        "the demo: a background step's printed lines dropped",
        'tissue_sim_ros/demo/background.py',
        '    run.say = lines.append',
        '    run.say = lambda line: None',
        ['test/core/test_demo_background.py'],
    ),
    (
        "a parameter subset keeps its parent's index (lookups by name land on other parameters)",
        'tissue_sim_ros/core/mechanics/params.py',
        '        return self._trusted(params, {p.name: i for i, p in enumerate(params)})',
        '        return self._trusted(params, self._index)',
        ['test/core/test_validation.py'],
    ),
    (
        'a fast with_values skips validating the new value',
        'tissue_sim_ros/core/mechanics/params.py',
        '        return out.validated()',
        '        return out',
        ['test/core/test_validation.py'],
    ),
    (
        'matched subscribers counted from the total, which never falls',
        'tissue_sim_ros/nodes/common/subscribers.py',
        '        self.count = int(status.current_count)',
        '        self.count = int(status.total_count)',
        ['test/ros/test_subscribers.py'],
    ),
    (
        'delay_node: order lost across a live parameter change',
        'tissue_sim_ros/core/runtime/latency.py',
        "'_last_release', '_tx_end',",
        "'_tx_end',",
        ['test/ros/test_delay_node.py::test_order_is_kept_across_a_live_change_to_a_shorter'
         '_delay'],
    ),
    (
        'delay_node: the held delay measured from the release time, not the arrival',
        'tissue_sim_ros/nodes/delay_node.py',
        '            self._held_s.append(now - arrival)',
        '            self._held_s.append(now - release)',
        ['test/ros/test_entry_points.py::test_a_real_delay_node_delivers_its_configured_delay'
         '_and_every_message[100Hz]'],
    ),
    (
        'bag writer: metadata duration in microseconds',
        'tissue_sim_ros/core/io/bag_write.py',
        '        duration = (self._last_ns - self._first_ns) if final',
        '        duration = (self._last_ns - self._first_ns) // 1000 if final',
        ['test/core/test_bags.py::test_metadata_times_and_counts_are_the_messages_own'],
    ),
    (
        'latency: the time model correlated over messages, not time',
        'tissue_sim_ros/core/runtime/latency.py',
        '        log_odds = self._paths[0].log_odds(arrival_s)',
        '        log_odds = self._paths[0].log_odds(self.seq * 1e-3)',
        ['test/core/test_latency.py::test_time_model_delivers_the_configured_delay_at_any'
         '_message_rate_with_order_kept'],
    ),
    (
        'cdr: float64 fields aligned to 4 bytes, not 8',
        'tissue_sim_ros/core/io/cdr.py',
        '    return 4 + (body + 7) // 8 * 8',
        '    return 4 + (body + 3) // 4 * 4',
        ['test/core/test_cdr.py::test_big_endian_point_is_the_bytes_written_by_hand',
         'test/ros/test_cdr_rclpy.py'],
    ),
    (
        'latency: a capped path still jumps by the uncapped law (marginal lost)',
        'tissue_sim_ros/core/runtime/latency.py',
        '                upper = np.exp(-np.logaddexp(0.0, grid)) * speed / lam',
        '                upper = np.exp(-np.logaddexp(0.0, grid))',
        ['test/core/test_latency.py::test_a_capped_fall_keeps_the_marginal_exact_and_never'
         '_falls_faster'],
    ),
    (
        'latency: the draining path falls slower than its rate',
        'tissue_sim_ros/core/runtime/latency.py',
        '            return level - self.rate_per_s * dt_s',
        '            return level - 0.8 * self.rate_per_s * dt_s',
        ['test/core/test_latency.py::test_the_draining_path_is_uniform_in_u_has_the_stated'
         '_autocorrelation_and_never_falls_fast'],
    ),
    (
        'latency: order kept without counting the held-back messages',
        'tissue_sim_ros/core/runtime/latency.py',
        '            self.held_back += 1',
        '            pass',
        ['test/core/test_latency.py::test_preserve_order_never_overtakes_and_reorder_does'],
    ),
    (
        'link transport: Fast DDS left on shared memory',
        'tissue_sim_ros/nodes/common/transport.py',
        "    return ({'FASTDDS_BUILTIN_TRANSPORTS': LINK_TRANSPORT},",
        '    return ({},',
        ['test/ros/test_transport.py'],
    ),
    (
        "link transport: the user's own Fast DDS settings overridden",
        'tissue_sim_ros/nodes/common/transport.py',
        '        if environ.get(name):',
        '        if False:',
        ['test/ros/test_transport.py'],
    ),
    (
        'delay_node: jitter drawn per message by default',
        'tissue_sim_ros/nodes/delay_node.py',
        "            str(defaults.get('jitter_model', 'time')),",
        "            str(defaults.get('jitter_model', 'per_message')),",
        ['test/ros/test_entry_points.py::test_a_real_delay_node_delivers_its_configured_delay'
         '_and_every_message'],
    ),
    (
        'latency: order kept against the rate and slot release times',
        'tissue_sim_ros/core/runtime/latency.py',
        '        self._last_release = max(self._last_release, release)\n'
        '        if self.config.rate_bytes_per_s > 0.0:\n'
        '            release = self._rate_release(release, size_bytes)\n'
        '        if self.config.slot_s > 0.0:\n'
        '            release = self._slot_release(release, size_bytes)\n',
        '        if self.config.rate_bytes_per_s > 0.0:\n'
        '            release = self._rate_release(release, size_bytes)\n'
        '        if self.config.slot_s > 0.0:\n'
        '            release = self._slot_release(release, size_bytes)\n'
        '        self._last_release = max(self._last_release, release)\n',
        ['test/core/test_latency.py::test_rate_and_slot_together_keep_the_delay_bounded'],
    ),
    (
        'parameter docs: ranges left out',
        'tissue_sim_ros/nodes/common/param_docs.py',
        "        return f'{r.from_value:g} … {r.to_value:g}'",
        "        return ''",
        ['test/ros/test_param_docs.py'],
    ),
    (
        'test domains: every xdist worker on one ROS domain',
        'test/suite_env.py',
        '    return base + int(worker[2:])',
        '    return base',
        ['test/test_conftest.py'],
    ),
    (
        'starts: the best counted strictly within 1 %',
        'tissue_sim_ros/core/identification/starts.py',
        '        return [int(i) for i in np.flatnonzero(c <= c.min() * (1.0 + within) + 1e-300)]',
        '        return [int(i) for i in np.flatnonzero(c < c.min() * (1.0 + within))]',
        ['test/core/test_starts.py'
         '::test_the_best_is_counted_within_one_percent_at_its_exact_boundary'],
    ),
    (
        'starts: the lag from the residual with its sign flipped',
        'tissue_sim_ros/core/identification/starts.py',
        '    new = tau - num / den',
        '    new = tau + num / den',
        ['test/core/test_starts.py::test_the_lag_start_reads_the_missing_lag_off_the_residual'],
    ),
    (
        'starts: the profile lets the onset move',
        'tissue_sim_ros/core/identification/starts.py',
        '        free[j] = False',
        '        free[j] = movable[j]',
        ['test/core/test_starts.py'
         '::test_the_profile_holds_the_onset_over_the_depth_range_and_keeps_the_best'],
    ),
    (
        'starts: auto never stops early',
        'tissue_sim_ros/core/identification/fitting.py',
        '        if auto and queue and log_.run >= minimum and log_.confirmed() and at_noise:',
        '        if False:',
        ['test/core/test_starts.py'
         '::test_auto_stops_once_two_starts_agree_and_an_integer_runs_every_start'],
    ),
    (
        'starts on workers: the lag start no longer follows the first optimum',
        'tissue_sim_ros/core/identification/fitting.py',
        "        if not lag_tried and 'tau_sensor' in tr.free:",
        '        if False:',
        ['test/core/test_starts.py::test_starts_on_worker_processes_give_the_serial_fit'],
    ),
    (
        'starts on workers: read back in the order they finished',
        'tissue_sim_ros/core/identification/fitting.py',
        '        for (label, _), (outcome, nfev) in zip(queue, outcomes):',
        '        for (label, _), (outcome, nfev) in zip(queue, outcomes[::-1]):',
        ['test/core/test_starts.py::test_starts_on_worker_processes_give_the_serial_fit'],
    ),
    (
        'starts on workers: their evaluations not counted',
        'tissue_sim_ros/core/identification/fitting.py',
        '            problem.nfev += nfev',
        '            problem.nfev += 0',
        ['test/core/test_starts.py::test_starts_on_worker_processes_give_the_serial_fit'],
    ),
    (
        'pools: a daemonic process forks workers',
        'tissue_sim_ros/core/identification/parallel.py',
        '            and not multiprocessing.current_process().daemon',
        '            and True',
        ['test/core/test_parallel.py::test_a_fit_in_a_daemonic_worker_solves_its_starts_there'],
    ),
    (
        'starts: the optimum check always agrees',
        'tissue_sim_ros/core/identification/fitting.py',
        '        return self.ratio <= OPTIMUM_TOLERANCE',
        '        return True',
        ['test/core/test_starts.py'
         '::test_check_optimum_finds_a_fit_that_stopped_short_and_confirms_one_that_did_not'],
    ),
    (
        'starts: relaxation times placed ignoring the fixed branches',
        'tissue_sim_ros/core/identification/starts.py',
        "    taken = [math.log(values[f'b{i}'] / values[f'k{i}']) for i in branches if i not in"
        ' free_b',
        '    taken = [0.0 for i in branches if i is None',
        ['test/core/test_starts.py'
         '::test_the_relaxation_start_places_only_the_branches_it_may_move'],
    ),
    (
        'batch: a changed input counts as current',
        'tissue_sim_ros/batch/tasks.py',
        "    return (rec.get('status') in ('done', 'diverged') and rec.get('input_sha256') =="
        ' digest',
        "    return (rec.get('status') in ('done', 'diverged') and digest is not None",
        ['test/test_batch.py'
         '::test_a_batch_gives_the_single_commands_json_reports_the_malformed_and_reruns_nothing'],
    ),
    (
        'batch: a diverged bag passes the gate',
        'tissue_sim_ros/cli.py',
        '    return 1 if res.failed or res.diverged else 0',
        '    return 1 if res.failed else 0',
        ['test/test_batch.py'
         '::test_a_replay_batch_is_a_regression_gate_that_fails_on_one_diverged_bag'],
    ),
    (
        'held-out z ignores coloured noise',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '        spread = float(np.sum(delta * delta)) * (1.0 + rho) / (1.0 - rho)',
        '        spread = float(np.sum(delta * delta))',
        ['test/core/test_held_out.py'],
    ),
    (
        'held-out z without the factor 2 of the cross term',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '        return gain / (2.0 * noise_N * math.sqrt(spread))',
        '        return gain / (noise_N * math.sqrt(spread))',
        ['test/core/test_held_out.py'],
    ),
    (
        'held-out z gate off by one sd',
        'tissue_sim_ros/core/identification/diagnosis.py',
        '    cv_consistent = math.isnan(cv_t) or cv_t >= CV_T_MIN or cv_z >= CV_Z_MIN',
        '    cv_consistent = math.isnan(cv_t) or cv_t >= CV_T_MIN or cv_z > CV_Z_MIN',
        ['test/core/test_diagnosis_grid.py::test_an_inconsistent_held_out_gain_is_not_enough'],
    ),
    (
        'power-law damper floor in newtons',
        'tissue_sim_ros/core/mechanics/kernels.py',
        '    q = max(abs(g) / f_ref, min(POWER_FORCE_FLOOR_N / f_ref, POWER_RATE_FLOOR_MAX))',
        '    q = max(abs(g) / f_ref, POWER_FORCE_FLOOR_N / f_ref)',
        ['test/core/test_presets_vs_reference.py'
         '::test_a_power_law_branch_of_negligible_size_relaxes_at_its_own_rate'],
    ),
    (
        'auto stops on starts that agree far above the noise',
        'tissue_sim_ros/core/identification/fitting.py',
        '        at_noise = not log_.best_over_noise > NOISE_CONSISTENT  # NaN: no yardstick',
        '        at_noise = True',
        ['test/core/test_starts.py'
         '::test_auto_keeps_going_while_its_starts_agree_far_above_the_noise'],
    ),
    (
        'the refinement with the exact trust-region solver',
        'tissue_sim_ros/core/identification/fitting.py',
        "REFINE_TR_SOLVER = 'lsmr'",
        "REFINE_TR_SOLVER = 'exact'",
        ['test/core/test_fitting.py'
         '::test_the_full_resolution_refinement_stops_on_its_tolerance_where_a_parameter_is_dead'],
    ),
    (
        'the crawl switch never fires',
        'tissue_sim_ros/core/identification/fitting.py',
        'CRAWL_GAIN = 1e-3',
        'CRAWL_GAIN = 0.0',
        ['test/core/test_fitting.py'
         '::test_a_solve_that_crawls_goes_on_with_lsmr_to_as_low_a_cost_in_fewer_evaluations'],
    ),
    (
        'a crawl stops the solve instead of going on with LSMR',
        'tissue_sim_ros/core/identification/fitting.py',
        '    if crawl.crawled and r.nfev < max_nfev:',
        '    if False:',
        ['test/core/test_fitting.py'
         '::test_a_solve_that_crawls_goes_on_with_lsmr_to_as_low_a_cost_in_fewer_evaluations'],
    ),
    (
        'a stall stops nothing',
        'tissue_sim_ros/core/identification/fitting.py',
        'STALL_BIC_UNITS = 1.0',
        'STALL_BIC_UNITS = 0.0',
        ['test/core/test_fitting.py::test_a_stalled_fit_ends_within_the_verdicts_resolution_of'
         '_the_full_walk'],
    ),
    (
        'a stall at exactly a unit per window',
        'tissue_sim_ros/core/identification/fitting.py',
        '        if gain < self.stall_gain * self.costs[-1]:',
        '        if gain <= self.stall_gain * self.costs[-1]:',
        ['test/core/test_fitting.py::test_a_solve_stops_once_a_window_gains_less_than_a_bic_unit'],
    ),
    (
        "a coarse stage's stall counted on its own samples",
        'tissue_sim_ros/core/identification/fitting.py',
        "        coarse.bic_samples = 0 if stall_stop == 'none' else n_samples\n",
        "        coarse.bic_samples = 0 if stall_stop == 'none' else sum(\n"
        '            e.time_s.size for e in coarse.experiments)\n',
        ['test/core/test_fitting.py::test_a_fit_stops_on_a_stall_where_it_is_asked_to_on_the'
         '_whole_datas_samples'],
    ),
    (
        "the reported optimum's refinement stops on a stall too",
        'tissue_sim_ros/core/identification/fitting.py',
        "        problem.bic_samples = n_samples if stall_stop == 'all' else 0\n"
        '        problem.nfev = coarse_nfev',
        '        problem.bic_samples = n_samples\n'
        '        problem.nfev = coarse_nfev',
        ['test/core/test_fitting.py::test_a_fit_stops_on_a_stall_where_it_is_asked_to_on_the'
         '_whole_datas_samples'],
    ),
    (
        'a lone start stops on a stall',
        'tissue_sim_ros/core/identification/fitting.py',
        "        ranked = stall_stop == 'starts' and (bool(also_from) or starts != 1)\n",
        "        ranked = stall_stop == 'starts'\n",
        ['test/core/test_fitting.py::test_a_fit_stops_on_a_stall_where_it_is_asked_to_on_the'
         '_whole_datas_samples'],
    ),
    (
        'a best start that stalled is left where it stopped',
        'tissue_sim_ros/core/identification/fitting.py',
        '    if finish_stalled and best_stalled:',
        '    if False:',
        ['test/core/test_fitting.py::test_a_best_start_that_stalled_walks_on_to_the_optimum'
         '_where_asked'],
    ),
    (
        'the measurement correction at a fixed half gain',
        'tissue_sim_ros/core/teleop/predictor.py',
        '        return c.gain(lag) * error_N',
        '        return 0.5 * error_N',
        ['test/core/test_correction.py::test_at_zero_delay_the_output_is_the_measured_force'],
    ),
    (
        'the correction gain unclipped',
        'tissue_sim_ros/core/teleop/correction.py',
        '    return min(max(float(now @ past) / den, 0.0), 1.0)',
        '    return float(now @ past) / den',
        ['test/core/test_correction.py::test_the_gain_is_the_lag_regression_of_the_error_record'],
    ),
    (
        'the correction gain 0 without a lag pair for a prior (the model alone for a round trip)',
        'tissue_sim_ros/core/teleop/correction.py',
        '        self._without_pairs = 0.0 if fitted else 1.0',
        '        self._without_pairs = 0.0',
        ['test/core/test_correction.py'
         '::test_a_prior_lowers_the_first_contact_error_and_a_wrong_one_is_no_worse_than_direct'],
    ),
    (
        'the correction gain 1 without a lag pair for a fitted model (its residual fed forward)',
        'tissue_sim_ros/core/teleop/correction.py',
        '        self._without_pairs = 0.0 if fitted else 1.0',
        '        self._without_pairs = 1.0',
        ['test/core/test_correction.py'
         '::test_without_a_lag_pair_a_fitted_model_gets_gain_0_and_a_prior_1'],
    ),
    (
        'the predictor without its measurement correction',
        'tissue_sim_ros/core/teleop/interface.py',
        '    measurement_correction: bool = True',
        '    measurement_correction: bool = False',
        ['test/core/test_correction.py'
         '::test_on_the_bench_the_corrected_predictor_is_never_worse_than_direct_feedback'],
    ),
    (
        'the two-port layer spends energy it has not received',
        'tissue_sim_ros/core/teleop/two_port.py',
        '            if self.enabled and -work > left_J:',
        '            if self.enabled and -work > left_J + 1e-6:',
        ['test/core/test_two_port.py::test_the_observed_energy_is_never_negative',
         'test/core/test_two_port.py'
         '::test_a_step_that_would_spend_just_over_the_budget_spends_exactly_the_budget'],
    ),
    (
        'the predictor through the two-port layer on the split budget',
        'tissue_sim_ros/core/teleop/bench.py',
        "    budget = 'net' if predictor is not None else 'split'",
        "    budget = 'split'",
        ['test/core/test_two_port.py'
         '::test_on_the_bench_the_two_port_layer_on_the_predictor_neither_chatters_nor_injects'],
    ),
    (
        "the net budget without the operator's work",
        'tissue_sim_ros/core/teleop/two_port.py',
        "        return self.received_J + (self.energy_in_J if self.budget == 'net' else 0.0)",
        '        return self.received_J',
        ['test/core/test_two_port.py'
         '::test_the_net_budget_lets_a_local_spring_return_what_the_operator_stored'],
    ),
    (
        "the operator's work spent on a force through the channel",
        'tissue_sim_ros/core/teleop/two_port.py',
        '        spendable_J = (self._arrived_J if from_model else self.received_J)',
        '        spendable_J = self._arrived_J',
        ['test/core/test_two_port.py::test_the_observed_energy_is_never_negative'],
    ),
    (
        "the bench's predictor never says its force is the delayed one",
        'tissue_sim_ros/core/teleop/bench.py',
        '            f_fb = pc.step(wanted, v, h, from_model=predictor.using_model).force_N',
        '            f_fb = pc.step(wanted, v, h, from_model=True).force_N',
        ['test/core/test_two_port.py'
         '::test_on_the_bench_the_two_port_layer_on_the_predictor_neither_chatters_nor_injects'],
    ),
    (
        'the two-port cut force returns at once',
        'tissue_sim_ros/core/teleop/two_port.py',
        '        if self.enabled and f > self._allowed_N:',
        '        if False:',
        ['test/core/test_two_port.py'
         '::test_on_the_bench_the_two_port_layer_on_the_predictor_neither_chatters_nor_injects'],
    ),
    (
        'the prior shown at the mean of its range',
        'tissue_sim_ros/core/teleop/interface.py',
        '        return 2.0 * low * high / (low + high)',
        '        return 0.5 * (low + high)',
        ['test/core/test_correction.py'
         '::test_the_prior_weight_has_the_smallest_worst_relative_error_over_its_range'],
    ),
    (
        "the prior's error measured against its unweighted force",
        'tissue_sim_ros/core/teleop/predictor.py',
        '                                        fitted=False, force_scale=self._model_scale)',
        '                                        fitted=False)',
        ['test/core/test_correction.py'
         '::test_at_zero_delay_a_weighted_prior_passes_the_measured_force'],
    ),
    (
        'a one-parameter fit with LSMR',
        'tissue_sim_ros/core/identification/fitting.py',
        "                          tr_solver=tr_solver if theta0.size > 1 else 'exact',"
        ' **options)',
        '                          tr_solver=tr_solver, **options)',
        ['test/core/test_fitting.py::test_a_fit_of_one_free_parameter_works'],
    ),
    (
        'tissue_force_node reports no returned energy',
        'tissue_sim_ros/nodes/tissue_force_node.py',
        '                q_e.vector.x = self._slave_energy.energy_in_J',
        '                q_e.vector.x = 0.0',
        ['test/ros/test_predictor_node.py'
         '::test_predictor_node_learns_the_tissue_and_displays_the_model'],
    ),
    (
        'a user effect replaces a catalog one',
        'tissue_sim_ros/core/identification/effect_api.py',
        '    old = EFFECTS.get(effect.id)',
        '    old = None',
        ['test/core/test_effect_api.py::test_a_catalog_id_cannot_be_taken'],
    ),
    (
        'a wrapper returning NaN passes its check',
        'tissue_sim_ros/core/identification/effect_api.py',
        '        if not np.all(np.isfinite(out)):',
        '        if False:',
        ['test/core/test_effect_api.py::test_a_malformed_effect_file_gets_one_clear_error'],
    ),
    (
        'force hooks in reverse order',
        'tissue_sim_ros/core/identification/effects.py',
        'key=lambda h: h[0].order)',
        'key=lambda h: -h[0].order)',
        ['test/core/test_effect_api.py::test_the_sensor_bias_is_added_after_the_specimen_factor'],
    ),
    (
        "an effect's declared start ignored",
        'tissue_sim_ros/core/identification/fitting.py',
        '            guess[n] = declared.start_value(scale)',
        '            guess[n] = 1.0',
        ['test/core/test_effect_api.py'
         '::test_a_structural_user_effect_runs_in_the_compiled_stepper_and_is_fitted'],
    ),
    (
        'a signed parameter in log coordinates',
        'tissue_sim_ros/core/identification/fitting.py',
        '                    and not template[n].lower < 0.0 for n in free]',
        '                    for n in free]',
        ['test/core/test_effect_api.py'
         '::test_a_signed_parameter_moves_linearly_a_positive_one_in_log'],
    ),
    (
        "the switch's offset with the newest error",
        'tissue_sim_ros/core/teleop/predictor.py',
        '            source = stepper.force_N + self._correction_N(as_of_last_step=True)',
        '            source = stepper.force_N + self._correction_N()',
        ['test/core/test_correction.py::test_at_zero_delay_the_output_is_the_measured_force'],
    ),
    (
        'uniaxial strain not from the first sample',
        'tissue_sim_ros/core/io/uniaxial.py',
        '(ratio - ratio[0]) * length_m',
        'ratio * length_m',
        ['test/core/test_uniaxial.py'
         '::test_the_mapping_is_strain_from_the_first_sample_and_stress_in_pa'],
    ),
    (
        'springpot with Gamma(1 - alpha)',
        'examples/effects/springpot.py',
        '    return c * out / gamma(2.0 - alpha)',
        '    return c * out / gamma(1.0 - alpha)',
        ['test/core/test_uniaxial.py'
         '::test_the_springpot_stress_is_the_fractional_derivative_of_a_ramp_and_hold'],
    ),
    (
        'tissue_force_node ignores effects_modules',
        'tissue_sim_ros/nodes/tissue_force_node.py',
        "            load_effects_modules(values['effects_modules'])",
        '            pass',
        ['test/ros/test_tissue_force_node.py'
         '::test_a_user_effect_runs_in_the_node_as_in_the_core'],
    ),
    (
        "a subset refit's linearised step left in scaled columns",
        'tissue_sim_ros/core/identification/fitting.py',
        '        steps.append((rows, np.clip(theta + step / scale,',
        '        steps.append((rows, np.clip(theta + step,',
        ['test/core/test_fitting.py'
         '::test_a_subset_refit_starts_at_the_linearised_refit_of_that_subset'],
    ),
    (
        "a subset refit's step without the fold's weights in the Jacobian",
        'tissue_sim_ros/core/identification/fitting.py',
        '        a = jac * rows[:, None] / scale',
        '        a = jac / scale',
        ['test/core/test_fitting.py'
         '::test_a_subset_refit_starts_at_the_linearised_refit_of_that_subset'],
    ),
    (
        'a subset refit starts where its step raised the cost',
        'tissue_sim_ros/core/identification/fitting.py',
        '                   if after < before else dict(values))',
        '                   if True else dict(values))',
        ['test/core/test_fitting.py'
         '::test_a_subset_refit_starts_at_the_linearised_refit_of_that_subset'],
    ),
    (
        'workers variable: 0 taken as a worker count',
        'tissue_sim_ros/core/identification/parallel.py',
        '        if n < 1:',
        '        if n < 0:',
        ['test/core/test_parallel.py::test_the_workers_variable_sets_the_default'
         '_and_a_bad_value_says_what_was_expected'],
    ),
    (
        'force memo: a fork does not wait for a thread inside the memo',
        'tissue_sim_ros/core/identification/force_memo.py',
        "        if hasattr(os, 'register_at_fork'):",
        '        if False:',
        ['test/core/test_force_memo.py::test_a_fork_while_another_thread_is_inside_the_memo'
         '_waits_for_it'],
    ),
    (
        'force memo: a run on other sample times trusted on its key',
        'tissue_sim_ros/core/identification/force_memo.py',
        '                if (fam is family and (t_kept is time_s or np.array_equal(t_kept,'
        ' time_s))',
        '                if (fam is family and True',
        ['test/core/test_force_memo.py'],
    ),
    (
        'force memo: a run trusted on its key alone',
        'tissue_sim_ros/core/identification/force_memo.py',
        '                        and (depth_kept is depth_m or np.array_equal(depth_kept,'
        ' depth_m))):',
        '                        and True):',
        ['test/core/test_force_memo.py'],
    ),
    (
        'force memo: the kept force handed out, not a copy',
        'tissue_sim_ros/core/identification/force_memo.py',
        '                    return f_kept.copy()',
        '                    return f_kept',
        ['test/core/test_force_memo.py'],
    ),
    (
        'force memo: the most recent run forgotten first',
        'tissue_sim_ros/core/identification/force_memo.py',
        '                    _, gone = self._entries.popitem(last=False)',
        '                    _, gone = self._entries.popitem()',
        ['test/core/test_force_memo.py'],
    ),
    (
        "diagnosis: a candidate fit's starts on a pool whatever the diagnosis' workers",
        'tissue_sim_ros/core/identification/diagnosis.py',
        '               stage=stage, workers=workers)',
        '               stage=stage)',
        ['test/core/test_parallel.py::test_a_diagnosis_with_one_worker_stays_in_this_process'],
    ),
    (
        'column threads: never a pool',
        'tissue_sim_ros/core/identification/parallel.py',
        '    if threads <= 1:',
        '    if True:',
        ['test/core/test_parallel.py::test_a_fits_jacobian_columns_run_on_threads_and_give'
         '_the_same_fit'],
    ),
    (
        'column threads: a fit that names workers solves its columns serially',
        'tissue_sim_ros/core/identification/fitting.py',
        "               'workers': column_map(threads)}",
        "               'workers': None}",
        ['test/core/test_parallel.py::test_a_fits_jacobian_columns_run_on_threads_and_give'
         '_the_same_fit'],
    ),
    (
        'replay: a changed branch read from the recorded run',
        'tissue_sim_ros/core/mechanics/kernels.py',
        '                    if changed[b]:',
        '                    if False:',
        ['test/core/test_replay.py'],
    ),
    (
        'replay: still following the recorded run after its surface came free',
        'tissue_sim_ros/core/mechanics/kernels.py',
        '                synced = synced and contact_steps[k] != 0.0 and s[STATE_CONTACT] != 0.0',
        '                synced = synced and s[STATE_CONTACT] != 0.0',
        ['test/core/test_replay.py'],
    ),
    (
        'replay: still following the recorded run after its own surface came free',
        'tissue_sim_ros/core/mechanics/kernels.py',
        '                    synced = False',
        '                    synced = True',
        ['test/core/test_replay.py'],
    ),
    (
        'replay: every step recorded as at the tool',
        'tissue_sim_ros/core/mechanics/kernels.py',
        '            contact_steps[k] = s[STATE_CONTACT]',
        '            contact_steps[k] = 1.0',
        ['test/core/test_replay.py'],
    ),
    (
        'force memo: a run that moves every branch replayed, not recorded',
        'tissue_sim_ros/core/identification/force_memo.py',
        '    if nb == 0 or all(changed):',
        '    if nb == 0:',
        ['test/core/test_replay.py::test_changed_branches_names_the_branches_a_replay'
         '_integrates', 'test/core/test_force_memo.py'],
    ),
    (
        'force memo: a recorded run on other depths followed',
        'tissue_sim_ros/core/identification/force_memo.py',
        '                        and _same(base[3], depth_m)):',
        '                        and True):',
        ['test/core/test_force_memo.py'],
    ),
    (
        'force memo: a bonded run follows a unilateral record',
        'tissue_sim_ros/core/identification/force_memo.py',
        '    if a[0] != b[0] or a[1] != b[1] or a[3] != b[3]:',
        '    if a[0] != b[0] or a[1] != b[1]:',
        ['test/core/test_force_memo.py'],
    ),
    (
        "diagnosis: a held-out refit's Jacobian on the cores' threads whatever the workers",
        'tissue_sim_ros/core/identification/diagnosis.py',
        '            uncertainty=False, sample_mask=[~m for m in held_out], workers=workers)',
        '            uncertainty=False, sample_mask=[~m for m in held_out])',
        ['test/core/test_parallel.py::test_a_diagnosis_with_one_worker_stays_in_this_process'],
    ),
    (
        "identifiability: a full refit's Jacobian on the cores' threads whatever the workers",
        'tissue_sim_ros/core/identification/identifiability.py',
        '            max_step_s=base.max_step_s, workers=workers)',
        '            max_step_s=base.max_step_s)',
        ['test/core/test_parallel.py::test_an_identifiability_refit_takes_the_diagnosis_workers'
         '_for_its_columns'],
    ),
    (
        'cli: every command built in full whatever command runs',
        'tissue_sim_ros/cli.py',
        '        return only is None or only == command',
        '        return True',
        ['test/core/test_cli.py::test_each_command_alone_has_the_options_of_the_whole_parser',
         'test/core/test_layering.py::test_the_help_and_record_help_load_no_mechanics'],
    ),
    (
        'cli: the effect registry loaded for the bare help and record too',
        'tissue_sim_ros/cli.py',
        '    if command not in NO_EFFECTS:',
        '    if True:',
        ['test/core/test_layering.py::test_the_help_and_record_help_load_no_mechanics'],
    ),
    (
        "golden: a scenario's depth off by 0.1 mm (the regenerated bag no longer the checked-in)",
        'tissue_sim_ros/demo/golden.py',
        "            P.Protocol('ramp', 0.8, np.array([0.0, 0.05, 0.8]), np.array([-2e-4, -2e-4,"
        ' 4.5e-3])),',
        "            P.Protocol('ramp', 0.8, np.array([0.0, 0.05, 0.8]), np.array([-2e-4, -2e-4,"
        ' 4.6e-3])),',
        ['test/ros/test_readme_ros.py::test_readme_bag_commands_run_as_written'],
    ),
]


# the tests run with the venv's tools first on PATH (colcon, the ament linters), as the
# suite does: without it a ROS test's fixture errored and its mutant counted as caught
ENV = dict(os.environ, PATH=os.pathsep.join([str(Path(sys.executable).parent),
                                             os.environ.get('PATH', '')]))


def outcome(returncode: int, last_line: str) -> str:
    """CAUGHT when a test failed; MISSED when all passed; ERROR when they could not run.

    A run that only errored (a fixture or a collection error, no failed test) did not
    test the mutant, so it is not a catch.
    """
    if returncode == 0:
        return 'MISSED'
    if ' failed' in last_line:
        return 'CAUGHT'
    return 'ERROR'


def main(argv: list[str]) -> int:
    if argv[:1] == ['--list']:
        for name, f, _a, _b, tests in M:
            print(f'{name:60s} {f}  ->  {" ".join(tests)}')
        print(f'{len(M)} mutants')
        return 0
    only = argv
    missed, ran, t_all = [], 0, time.monotonic()
    for name, f, a, b, tests in M:
        if only and not any(o in name for o in only):
            continue
        p = Path(f)
        s = p.read_text()
        assert s.count(a) == 1, (name, s.count(a))
        p.write_text(s.replace(a, b))
        t0 = time.monotonic()
        try:
            r = subprocess.run(
                [sys.executable, '-m', 'pytest', '-q', '-x', '-p', 'no:cacheprovider', *tests],
                capture_output=True,
                text=True,
                timeout=900,
                env=ENV,
            )
        finally:
            p.write_text(s)
        ran += 1
        last = (r.stdout.strip().splitlines() or [''])[-1]
        verdict = outcome(r.returncode, last)
        if verdict != 'CAUGHT':
            missed.append(name)
        print(f'{verdict:7s} {name:60s} {time.monotonic() - t0:5.1f} s  {last}', flush=True)
    print(f'{ran - len(missed)} of {ran} mutants caught in {time.monotonic() - t_all:.0f} s'
          + (f'; not caught: {", ".join(missed)}' if missed else ''))
    return 1 if missed or not ran else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
