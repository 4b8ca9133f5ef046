# Writes OUT with `#define REWAM_GIT_COMMIT "<commit>[-dirty]"` for SOURCE_DIR, at build time (run by the
# rewam_git_commit target on every build), rewriting the file only when the commit changes, so that a report's
# metadata names the commit its binary was built from, not the one CMake was configured at.
set(commit "unknown")
find_package(Git QUIET)
if(GIT_FOUND)
  execute_process(COMMAND ${GIT_EXECUTABLE} describe --always --dirty --abbrev=12 WORKING_DIRECTORY ${SOURCE_DIR}
                  OUTPUT_VARIABLE described OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET RESULT_VARIABLE rc)
  if(rc EQUAL 0 AND described)
    set(commit "${described}")
  endif()
endif()
set(content "#pragma once\n#define REWAM_GIT_COMMIT \"${commit}\"\n")
if(EXISTS "${OUT}")
  file(READ "${OUT}" old)
endif()
if(NOT old STREQUAL content)
  file(WRITE "${OUT}" "${content}")
endif()
