# rewam::refine: the solver-backed trajectory refiner. Torch-free: it links rewam::solvers and rewam::core only
# (plan-and-refine with the model is rewam::planner).
add_library(rewam_refine
  src/drivable_field.cc
  src/formulation.cc
  src/refiner.cc
  src/refine_set.cc
  src/swept_collision.cc
)
add_library(rewam::refine ALIAS rewam_refine)
set_target_properties(rewam_refine PROPERTIES OUTPUT_NAME rewam_refine EXPORT_NAME refine)
target_include_directories(rewam_refine PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                               $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
find_package(Threads REQUIRED)
target_link_libraries(rewam_refine PUBLIC rewam::solvers rewam::core PRIVATE Threads::Threads $<BUILD_INTERFACE:rewam_warnings>)

install(TARGETS rewam_refine EXPORT rewamTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})

# The plan-and-refine layer above the refiner (its own target, so that rewam::refine stays torch-free).
add_subdirectory(planner)
