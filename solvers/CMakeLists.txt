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
  target_link_libraries(rewam_solvers PRIVATE $<BUILD_INTERFACE:PkgConfig::IPOPT> ${CMAKE_DL_LIBS})
  # Eigen's sparse LDL^T in Ipopt's MA27 slot (ipopt_eigen_ldlt.cc says why): a module ipopt_solver.cc dlopens by
  # its full path and hands to Ipopt's HSL loader (LSL_setMA27). It is found next to librewam_solvers in the build
  # tree and in the private folder rewam/ below it when installed: outside the dynamic loader's search path and
  # ldconfig's cache, and with no SONAME (a MODULE has none), so installing rewam can give it to no other program.
  add_library(rewam_ipopt_eigen_ldlt MODULE src/ipopt_eigen_ldlt.cc)
  target_link_libraries(rewam_ipopt_eigen_ldlt PRIVATE Eigen3::Eigen $<BUILD_INTERFACE:rewam_warnings>)
  set_target_properties(rewam_ipopt_eigen_ldlt PROPERTIES
    LIBRARY_OUTPUT_DIRECTORY $<TARGET_FILE_DIR:rewam_solvers> CXX_VISIBILITY_PRESET hidden)
  add_dependencies(rewam_solvers rewam_ipopt_eigen_ldlt)
  target_compile_definitions(rewam_solvers PRIVATE
    REWAM_IPOPT_LDLT_NAME="$<TARGET_FILE_NAME:rewam_ipopt_eigen_ldlt>"
    REWAM_IPOPT_LDLT_BUILD_PATH="$<TARGET_FILE:rewam_ipopt_eigen_ldlt>"
    REWAM_IPOPT_LDLT_INSTALL_PATH="${CMAKE_INSTALL_FULL_LIBDIR}/rewam/$<TARGET_FILE_NAME:rewam_ipopt_eigen_ldlt>")
  install(TARGETS rewam_ipopt_eigen_ldlt LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}/rewam)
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
