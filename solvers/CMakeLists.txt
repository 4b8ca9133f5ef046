add_library(rewam_solvers
  src/build_info.cc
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

install(TARGETS rewam_solvers EXPORT rewamTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
