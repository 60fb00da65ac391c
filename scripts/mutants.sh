#!/usr/bin/env bash
# Mutation testing (cosmic-ray, the `dev` extra) of one module with the tests aimed at it.
# Not part of the default CI run. Scores and survivors: docs/testing.md.
#
#   scripts/mutants.sh [MODULE]        e.g. scripts/mutants.sh coordinator/graph.py
#   scripts/mutants.sh --survivors MODULE   run the last session's survivors again (new tests)
#   scripts/mutants.sh --list          the modules it knows and their tests
#
# Mutates the module IN PLACE in this tree, one mutant at a time, and restores it (the
# module must be committed: it is checked out again on exit). The session (config, sqlite,
# report) goes to .mutants/ (MUTANTS_DIR). MUTANTS_TIMEOUT: seconds per mutant (default 120).
# MUTANTS_FUNCS / MUTANTS_TESTS replace the functions / tests of the table for one run (e.g.
# MUTANTS_FUNCS=star_lambda2 scripts/mutants.sh coordinator/graph.py); MUTANTS_NAME names the
# session (default: the module's path).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

# module -> "tests|functions to restrict to (empty: the whole module)"
declare -A TARGETS=(
  [coordinator/graph.py]="tests/test_mut_graph.py tests/test_graph_assess.py tests/test_guarantee_edges.py tests/test_weights_graph.py|"
  [swarm/_fields.py]="tests/test_fields.py tests/test_protocol.py --deselect tests/test_protocol.py::test_fuzz_every_type_10000_payloads_only_protocol_errors|"
  [swarm/protocol.py]="tests/test_mut_protocol.py tests/test_protocol.py tests/test_fields.py --deselect tests/test_protocol.py::test_fuzz_every_type_10000_payloads_only_protocol_errors|_Message AgentPose Waypoint TargetStates Clock StepReport Measurement TargetEstimates TruthReport _no_ext decode from_dict"
  [deploy/gen_acl.py]="tests/test_gen_acl.py tests/test_deploy.py|identities _check_run _rule _role_rules _shared_rules acl_block"
  [swarm/bus.py]="tests/test_bus.py tests/test_log_records.py|key_matches _chunks_match"
  [coordinator/weights.py]="tests/test_weights_graph.py tests/test_graph_assess.py tests/test_guarantee_edges.py tests/test_mut_graph.py tests/test_mut_weights.py|"
  [coordinator/step_rows.py]="tests/test_guarantee_edges.py tests/test_mut_step_rows.py tests/test_reach.py tests/test_two_edge.py|collision_rows rows_within_reach cones_within_reach virtual_directions pair_cones join_cones band_caps Tree max_spanning_tree two_edge_links _across keep_tree tree_cones connected link_caps lost_links at_risk"
  [coordinator/formulation/collision.py]="tests/test_mut_formulation.py|"
  [coordinator/formulation/kcoverage.py]="tests/test_mut_formulation.py tests/test_kcoverage_agree.py|"
  [coordinator/formulation/caps.py]="tests/test_mut_formulation.py|"
  [coordinator/planner.py]="tests/test_mut_planner.py|Planner._judge Planner._retry Planner._cap_losses Planner._trust_tested Planner._remember Planner._rho Planner._check"
  [worldsim/replay.py]="tests/test_log_records.py tests/test_mut_replay.py|topic_filter"
  [worldsim/mcap_writer.py]="tests/test_mut_flush.py tests/test_log_records.py tests/test_recorder.py::test_lean_writer_writes_the_bytes_of_mcaps_writer|McapWriter.flush McapWriter._finish_chunk McapWriter._to_chunk"
  [worldsim/recorder.py]="tests/test_mut_flush.py|Recorder.flush"
  [coordinator/solvers/socp_fast.py]="tests/test_guarantee_edges.py tests/test_mut_socp_gap.py|_finish _single"
  [coordinator/solvers/sdp_ipm.py]="tests/test_guarantee_edges.py tests/test_mut_sdp_ipm.py|_verdict _residuals"
  [coordinator/solvers/sdp_blocks.py]="tests/test_sdp_ipm.py::test_newton_system_is_the_dense_one_and_gt_is_the_adjoint tests/test_sdp_ipm.py::test_fixed_agents_keep_the_cones_of_their_partners|DenseLmi Blocks.quad_x Blocks.add_quad Blocks.g_parts Blocks.gt_parts Blocks.epigraph_schur Blocks.dense_schur fix_agents"
  [coordinator/solvers/sdp_rows.py]="tests/test_sdp_ipm_full.py::test_min_motion_agrees_with_a_cvxpy_reference tests/test_sdp_ipm_full.py::test_the_socp_trace_cost_with_the_network_lmi_agrees_with_a_cvxpy_reference tests/test_sdp_ipm_full.py::test_the_sdp_trace_lmis_agree_with_a_cvxpy_reference tests/test_sdp_ipm_full.py::test_the_other_visibility_programs_agree|_motion _trace_lmis _t_is_lambda2"
  [coordinator/solvers/pairs.py]="tests/test_guarantee_edges.py tests/test_mut_step_rows.py tests/test_two_edge.py tests/test_blocks.py|pairs_within meeting_pairs delaunay_links RootedForest cover_tree implied_rows"
  [coordinator/solvers/blocks.py]="tests/test_blocks.py|"
  [coordinator/solvers/conic.py]="tests/test_blocks.py|linear_solver _solve check_options _refused"
  [coordinator/solvers/socp_step.py]="tests/test_fold.py tests/test_reach.py tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[sdp-None-None-sum_smallest-2] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[sdp-None-None-sum_smallest-3] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[sdp-None-spanning_tree-sum_smallest-2] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[sdp-None-spanning_tree-sum_smallest-3] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[sdp-0.06-None-sum_smallest-2] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[sdp-0.06-None-sum_smallest-3] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[sdp-0.06-spanning_tree-sum_smallest-2] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[sdp-0.06-spanning_tree-sum_smallest-3] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[socp-None-None-sum_smallest-2] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[socp-None-None-sum_smallest-3] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[socp-None-spanning_tree-sum_smallest-2] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[socp-None-spanning_tree-sum_smallest-3] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[socp-0.06-None-sum_smallest-2] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[socp-0.06-None-sum_smallest-3] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[socp-0.06-spanning_tree-sum_smallest-2] tests/test_fast_paths_agree.py::test_fast_path_agrees_with_cvxpy[socp-0.06-spanning_tree-sum_smallest-3] tests/test_blocks.py tests/test_star_cones.py::test_the_tree_of_parallel_sums_is_the_stars_lambda2 tests/test_star_cones.py::test_an_odd_and_an_even_count_of_leaves_alike tests/test_star_cones.py::test_agents_that_see_nothing_share_one_leaf_value tests/test_star_cones.py::test_combinations_stay_off_the_cone_program_past_k_2 tests/test_star_cones.py::test_combinations_on_the_cone_program_are_the_reference[socp-0.06-spanning_tree-2-2] tests/test_star_cones.py::test_combinations_on_the_cone_program_are_the_reference[sdp-0.06-None-2-3]|_all_but_largest _Layout _fixed _pulled_otherwise _implied _combinations _star _pair_order"
  [worldsim/steplog.py]="tests/test_steplog.py tests/test_bus.py tests/test_estimation_views.py|_Resends.is_new _step_of _order StepLog.add StepLog.end_step StepLog.wait_poses StepLog._write_ready StepLog._write"
  [worldsim/logtools.py]="tests/test_log_records.py tests/test_recorder.py|recover _copy_records"
  [coordinator/size.py]="tests/test_scale.py::test_a_crowd_too_dense_is_refused_in_one_line tests/test_scale.py::test_the_team_and_the_spread_the_refusal_suggests_fit tests/test_scale.py::test_the_crowd_check_counts_the_planners_collision_rows tests/test_scale.py::test_the_crowd_check_is_for_the_cone_programs_collision_rows_only tests/test_scale.py::test_the_crowd_check_leaves_the_other_backends_to_their_own_guards tests/test_scale.py::test_a_crowd_estimated_at_the_limit_is_taken|crowd_pairs crowd_seconds check_crowd"
  [swarm/run/launch.py]="tests/test_launch_guards.py --deselect tests/test_launch_guards.py::test_a_team_whose_processes_do_not_fit_is_refused_before_any_starts|available_bytes check_fleet"
)

if [[ ${1:-} == --list ]]; then
  for m in "${!TARGETS[@]}"; do echo "$m: ${TARGETS[$m]}"; done | sort
  exit 0
fi
again=0
if [[ ${1:-} == --survivors ]]; then  # run only the last session's survivors again (after new tests)
  again=1
  shift
fi
module=${1:-coordinator/graph.py}
spec=${TARGETS[$module]:-}
[[ -n $spec ]] || { echo "mutants.sh: no tests known for $module (see --list)" >&2; exit 2; }
tests=${MUTANTS_TESTS:-${spec%%|*}}
funcs=${MUTANTS_FUNCS:-${spec#*|}}
for t in $tests; do [[ $t == -* || -f ${t%%::*} ]] || { echo "mutants.sh: missing $t" >&2; exit 2; }; done
git diff --quiet -- "$module" || { echo "mutants.sh: $module has uncommitted changes" >&2; exit 2; }
trap 'git checkout -- "$module"' EXIT

command -v cosmic-ray >/dev/null || { echo "mutants.sh: pip install -e '.[dev]' (cosmic-ray)" >&2; exit 2; }
work=${MUTANTS_DIR:-.mutants}
mkdir -p "$work"
name=${MUTANTS_NAME:-$(echo "${module%.py}" | tr / _)}
cfg=$work/$name.toml
db=$work/$name.sqlite
cat > "$cfg" <<CFG
[cosmic-ray]
module-path = "$module"
timeout = ${MUTANTS_TIMEOUT:-120}
excluded-modules = []
test-command = "python -m pytest -x -q -p no:cacheprovider $tests"

[cosmic-ray.distributor]
name = "local"

# Left out: arithmetic turned into operators no float supports (//, %, **, shifts, bitwise:
# a TypeError at once, killed by any test that runs the line), "|" (here: type unions in
# annotations, never evaluated: equivalent) and comparisons turned into is / in.
[cosmic-ray.filters.operators-filter]
exclude-operators = [
  "core/ReplaceBinaryOperator_.*_(FloorDiv|Mod|Pow|RShift|LShift|BitOr|BitAnd|BitXor)$",
  "core/ReplaceBinaryOperator_BitOr_.*",
  "core/ReplaceComparisonOperator_.*_(Is|IsNot|In|NotIn)$",
]
CFG
export PYTHONPATH=$root${PYTHONPATH:+:$PYTHONPATH}  # this tree, not an editable install elsewhere
if [[ $again == 1 ]]; then
  [[ -f $db ]] || { echo "mutants.sh: no session $db to run again" >&2; exit 2; }
  python scripts/mutants_filter.py --reset-survivors "$db"
else
  cosmic-ray init "$cfg" "$db" --force
  # shellcheck disable=SC2086
  python scripts/mutants_filter.py "$db" "$module" $funcs
  cr-filter-operators "$db" "$cfg"
fi
cosmic-ray baseline "$cfg"
cosmic-ray exec "$cfg" "$db"
cr-report --show-diff --surviving-only "$db" > "$work/$name.survivors.txt"
python scripts/mutants_score.py "$db" | tee "$work/$name.score.txt"
echo "survivors: $work/$name.survivors.txt"
