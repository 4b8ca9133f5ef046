add_library(rewam_solvers
  src/build_info.cc
  src/problem.cc
  src/solver.cc
  src/examples.cc
  src/unavailable_backends.cc
)
add_library(rewam::solvers ALIAS rewam_solvers)
set_target_properties(rewam_solvers PROPERTIES OUTPUT_NAME rewam_solvers EXPORT_NAME solvers)
target_include_directories(rewam_solvers PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                                $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(rewam_solvers PUBLIC rewam::core PRIVATE $<BUILD_INTERFACE:rewam_warnings>)
target_compile_definitions(rewam_solvers PRIVATE
  REWAM_HAS_IPOPT=$<BOOL:${REWAM_WITH_IPOPT}>
  REWAM_HAS_CERES=$<BOOL:${REWAM_WITH_CERES}>
  REWAM_HAS_NLOPT=$<BOOL:${REWAM_WITH_NLOPT}>)

# Backends: linked PRIVATE, their headers only in src/. A backend that is OFF is a stub (unavailable_backends.cc).
if(REWAM_WITH_IPOPT)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
  target_sources(rewam_solvers PRIVATE src/ipopt_solver.cc)
  # Ipopt's headers are not warning-clean under our flags: include them as system headers.
  get_target_property(_ipopt_inc PkgConfig::IPOPT INTERFACE_INCLUDE_DIRECTORIES)
  target_include_directories(rewam_solvers SYSTEM PRIVATE ${_ipopt_inc})
  target_link_libraries(rewam_solvers PRIVATE $<BUILD_INTERFACE:PkgConfig::IPOPT>)
endif()
if(REWAM_WITH_NLOPT)
  find_package(NLopt REQUIRED)
  target_sources(rewam_solvers PRIVATE src/nlopt_solver.cc)
  target_link_libraries(rewam_solvers PRIVATE $<BUILD_INTERFACE:NLopt::nlopt>)
endif()
if(REWAM_WITH_CERES)
  find_package(Ceres REQUIRED)
  target_sources(rewam_solvers PRIVATE src/ceres_solver.cc)
  target_link_libraries(rewam_solvers PRIVATE $<BUILD_INTERFACE:Ceres::ceres>)
endif()

install(TARGETS rewam_solvers EXPORT rewamTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
