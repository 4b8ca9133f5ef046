# ctest driver: install the build tree into a scratch prefix, build the consumer against it, run it.
file(REMOVE_RECURSE ${WORK_DIR})
function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "failed (${rc}): ${ARGN}\n${out}\n${err}")
  endif()
  set(LAST_OUTPUT "${out}" PARENT_SCOPE)
endfunction()
run(${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${WORK_DIR}/prefix)
run(${CMAKE_COMMAND} -S ${SOURCE_DIR} -B ${WORK_DIR}/build -DCMAKE_PREFIX_PATH=${WORK_DIR}/prefix
    -DCMAKE_CXX_COMPILER=${CXX} -DCMAKE_BUILD_TYPE=Release)
run(${CMAKE_COMMAND} --build ${WORK_DIR}/build)
run(${WORK_DIR}/build/consumer ${DATA})
if(NOT LAST_OUTPUT MATCHES "rewam [0-9.]+: [0-9]+ scenes")
  message(FATAL_ERROR "unexpected consumer output: ${LAST_OUTPUT}")
endif()
message(STATUS "${LAST_OUTPUT}")

# rewam::refine alone is torch-free: nothing the dynamic loader would load for refine_only is a libtorch library
# (ldd lists the whole closure), and it refines.
run(ldd ${WORK_DIR}/build/refine_only)
set(ldd_output "${LAST_OUTPUT}")
if(ldd_output MATCHES "(libtorch|libc10|libcaffe2|librewam_model|librewam_planner)[^ ]*")
  message(FATAL_ERROR "refine_only (rewam::refine alone) loads ${CMAKE_MATCH_0}:\n${ldd_output}")
endif()
if(NOT ldd_output MATCHES "librewam_refine")
  message(FATAL_ERROR "refine_only does not load librewam_refine (static build?):\n${ldd_output}")
endif()
run(${WORK_DIR}/build/refine_only)
if(NOT LAST_OUTPUT MATCHES "rewam [0-9.]+ refine_only: refined, feasible")
  message(FATAL_ERROR "unexpected refine_only output: ${LAST_OUTPUT}")
endif()
message(STATUS "${LAST_OUTPUT}")

# The README's plan-and-refine example against the installed package, with a tiny model trained in a few steps by
# the installed `rewam` program.
file(WRITE ${WORK_DIR}/tiny.json [=[
{"model": {"d_model": 16, "heads": 2, "dit_blocks": 1, "world_blocks": 1, "ffn_mult": 2, "max_agents": 2,
           "max_lane_chunks": 6, "lane_points": 4, "levels": 2, "modes": 2, "flow_steps": 2},
 "train": {"world_steps": 2, "level1_steps": 2, "levelk_steps": 2, "k_train": 2, "batch_size": 4,
           "threads": 1, "log_every": 100, "checkpoint_every": 100, "val_scenes": 4, "val_modes": 2}}
]=])
run(${WORK_DIR}/prefix/bin/rewam generate --family car_following --count 2 --seed 1 -o ${WORK_DIR}/scenes.jsonl)
run(${WORK_DIR}/prefix/bin/rewam train --config ${WORK_DIR}/tiny.json --train ${WORK_DIR}/scenes.jsonl
    -o ${WORK_DIR}/tiny.pt)
run(${WORK_DIR}/build/plan_example ${WORK_DIR}/tiny.pt ${WORK_DIR}/scenes.jsonl)
if(NOT LAST_OUTPUT MATCHES "syn-car_following-1-0000000: mode [0-9]+ of 2, end \\(")
  message(FATAL_ERROR "unexpected plan_example output: ${LAST_OUTPUT}")
endif()
message(STATUS "${LAST_OUTPUT}")
