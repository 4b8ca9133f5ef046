find_package(Boost 1.71 REQUIRED)
find_package(pugixml REQUIRED)
find_package(nlohmann_json 3.9 REQUIRED)

add_library(rewam_core
  src/angles.cc
  src/geometry.cc
  src/geometry_repair.cc
  src/vehicle.cc
  src/trajectory.cc
  src/scene.cc
  src/scene_io.cc
  src/commonroad.cc
  src/render.cc
  src/plan_render.cc
  src/dataset_info.cc
  src/version.cc
)
# Evaluation (PDMS): issue 4.
target_sources(rewam_core PRIVATE src/eval/savgol.cc src/eval/simulator.cc src/eval/comfort.cc src/eval/pdms.cc
  src/eval/pdm_closed.cc src/eval/planner.cc src/eval/plans_io.cc src/eval/report.cc)
add_library(rewam::core ALIAS rewam_core)
set_target_properties(rewam_core PROPERTIES OUTPUT_NAME rewam_core EXPORT_NAME core)
target_include_directories(rewam_core PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                             $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(rewam_core PUBLIC Eigen3::Eigen
                                 PRIVATE Boost::headers pugixml::pugixml nlohmann_json::nlohmann_json
                                         $<BUILD_INTERFACE:rewam_warnings>)
target_compile_definitions(rewam_core PRIVATE BOOST_ALLOW_DEPRECATED_HEADERS)
set_source_files_properties(src/version.cc PROPERTIES COMPILE_DEFINITIONS REWAM_VERSION_STRING="${PROJECT_VERSION}")

install(TARGETS rewam_core EXPORT rewamTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})

# ---- the ReWAM model (libtorch stays private to this library) ------------------------------------------------------
find_package(Torch REQUIRED)
# libzip checks a model file's archive (every entry's CRC) before libtorch parses it. Through pkg-config: Debian's
# libzip CMake package also imports its command-line tools, which libzip-dev does not install.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)
add_library(rewam_model
  src/model/features.cc
  src/model/config.cc
  src/model/eval.cc
  src/model/net.cc
  src/model/model.cc
  src/model/train.cc
  src/model/fast.cc
  src/model/batched.cc
  src/model/distributed.cc
)
add_library(rewam::model ALIAS rewam_model)
set_target_properties(rewam_model PROPERTIES OUTPUT_NAME rewam_model EXPORT_NAME model)
target_link_libraries(rewam_model PUBLIC rewam_core
                                  PRIVATE ${TORCH_LIBRARIES} PkgConfig::LIBZIP nlohmann_json::nlohmann_json
                                          $<BUILD_INTERFACE:rewam_warnings>)
install(TARGETS rewam_model EXPORT rewamTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
# Synthetic interactive scenes and the interaction-intensity score (issue 3).
target_sources(rewam_core PRIVATE src/synthetic/sim.cc src/synthetic/families.cc src/synthetic/generator.cc
                                  src/interaction.cc)
target_include_directories(rewam_core PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
