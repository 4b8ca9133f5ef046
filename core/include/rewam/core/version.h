// rewam/core/version.h: the library version, for embedding applications to report.
#pragma once

namespace rewam {

[[nodiscard]] const char* Version();

}  // namespace rewam
