# rewam::planner: plan-and-refine (the level-k model's samples refined and selected). The one layer that needs the
# model, so the one that brings libtorch (through rewam::model, which keeps it private); rewam::refine stays
# torch-free.
add_library(rewam_planner src/planner.cc)
add_library(rewam::planner ALIAS rewam_planner)
set_target_properties(rewam_planner PROPERTIES OUTPUT_NAME rewam_planner EXPORT_NAME planner)
target_include_directories(rewam_planner PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                                $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
find_package(Threads REQUIRED)
find_package(nlohmann_json 3.9 REQUIRED)
target_link_libraries(rewam_planner PUBLIC rewam::refine rewam::model rewam::core
                                    PRIVATE Threads::Threads nlohmann_json::nlohmann_json
                                            $<BUILD_INTERFACE:rewam_warnings>)

install(TARGETS rewam_planner EXPORT rewamTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
