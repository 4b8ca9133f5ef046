// Small helpers shared by the core tests.
#pragma once

#include <gtest/gtest.h>

#include <functional>
#include <string>

#include "rewam/core/error.h"

namespace rewam::testing {

// The message of the rewam::Error that `parse` throws, or "" when it throws none.
inline std::string ErrorMessage(const std::function<void()>& parse) {
  try {
    parse();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// Replaces the first occurrence of `from` in `text` (which must be there).
inline std::string Replace(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

}  // namespace rewam::testing
