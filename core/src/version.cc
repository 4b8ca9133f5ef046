#include "rewam/core/version.h"

namespace rewam {

const char* Version() { return REWAM_VERSION_STRING; }

}  // namespace rewam
