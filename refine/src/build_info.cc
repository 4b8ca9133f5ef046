#include "rewam/refine/version.h"

namespace rewam {

const char* Version() { return REWAM_VERSION_STRING; }

}  // namespace rewam
