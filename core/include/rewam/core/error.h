// rewam/core/error.h: the one exception type thrown at API entry points for bad input.
//
// Programmer errors and bad input (a malformed file, a NaN, a degenerate polygon) raise rewam::Error with a message
// that names what is wrong: the file, the scene and the field. Outcomes of computations (a solver hitting its
// iteration limit, an infeasible problem) are never exceptions; they come back as status values.
#pragma once

#include <stdexcept>
#include <string>

namespace rewam {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace rewam
