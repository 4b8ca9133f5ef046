find_package(CLI11 REQUIRED)
add_executable(rewam
  main.cc
  cmd_data.cc
  cmd_solvers.cc
  cmd_train.cc
  cmd_merge.cc
)
target_sources(rewam PRIVATE cmd_eval.cc)
target_include_directories(rewam PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(rewam PRIVATE rewam::planner rewam::refine CLI11::CLI11 rewam_warnings)
install(TARGETS rewam RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
target_link_libraries(rewam PRIVATE rewam::model)
target_sources(rewam PRIVATE cmd_generate.cc)  # rewam generate (issue 3)
target_sources(rewam PRIVATE cmd_refine.cc)  # rewam refine (issue 6)
target_sources(rewam PRIVATE cmd_plan.cc)  # rewam plan (issue 8)
find_package(nlohmann_json 3.9 REQUIRED)
target_link_libraries(rewam PRIVATE nlohmann_json::nlohmann_json)
