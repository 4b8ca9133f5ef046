#include "commands.h"

namespace rewam::cli {

void AddDataCommands(CLI::App& app, Action& run) {
  (void)app;
  (void)run;
}

}  // namespace rewam::cli
