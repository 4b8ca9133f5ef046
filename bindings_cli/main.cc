// rewam: plan, refine, import data, generate scenes, train, evaluate, render, benchmark.
#include <exception>
#include <iostream>

#include "commands.h"
#include "rewam/core/error.h"
#include "rewam/core/version.h"

int main(int argc, char** argv) {
  CLI::App app{"rewam: interactive level-k motion planning with solver-backed refinement"};
  app.set_version_flag("--version", std::string("rewam ") + rewam::Version());
  app.require_subcommand(1);
  rewam::cli::Action run;
  rewam::cli::AddDataCommands(app, run);
  rewam::cli::AddEvalCommands(app, run);
  rewam::cli::AddTrainCommands(app, run);
  rewam::cli::AddGenerateCommands(app, run);
  rewam::cli::AddSolverCommands(app, run);
  rewam::cli::AddRefineCommands(app, run);
  rewam::cli::AddPlanCommands(app, run);
  rewam::cli::AddMergeCommands(app, run);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    return run ? run() : 0;
  } catch (const rewam::Error& e) {
    std::cerr << "rewam: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "rewam: internal error: " << e.what() << "\n";
    return 2;
  }
}
