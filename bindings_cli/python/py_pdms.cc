// bindings_cli/python/py_pdms.cc: NAVSIM's PDM Score (core/eval/pdms.h) of plans given as NumPy arrays. A plan is
// scored as `rewam eval --plans` scores it: SceneEvaluator(scene, options).Evaluate(8 poses), PDM-Closed alongside.
#include <atomic>
#include <memory>
#include <mutex>
#include <thread>

#include "bindings.h"
#include "rewam/core/error.h"

namespace rewam::py {
namespace {

eval::PdmsOptions PdmsOptionsFrom(bool extended, const std::string& lqr_jerk, const std::string& agent_rate) {
  eval::PdmsOptions o;
  o.extended = extended;
  o.tracker.jerk_form = eval::ParseJerkPenaltyForm(lqr_jerk);
  o.agent_rate = eval::ParseAgentRate(agent_rate);
  return o;
}

// The scene is copied and owned, since SceneEvaluator keeps a pointer to it.
class Evaluator {
 public:
  Evaluator(const Scene& scene, bool extended, const std::string& lqr_jerk, const std::string& agent_rate)
      : scene_(std::make_unique<Scene>(scene)), extended_(extended) {
    const eval::PdmsOptions options = PdmsOptionsFrom(extended, lqr_jerk, agent_rate);
    pyb::gil_scoped_release release;
    evaluator_ = std::make_unique<eval::SceneEvaluator>(*scene_, options);
  }

  pyb::dict Score(const pyb::object& plan) const {
    const std::vector<Pose2> poses = PosesFromArray(plan, "plan", kNavsimPoses);
    eval::SubScores s;
    {
      pyb::gil_scoped_release release;
      s = evaluator_->Evaluate(poses);
    }
    return SubScoresDict(s, extended_);
  }

  pyb::list ScoreBatch(const pyb::object& plans_arg, int threads) const {
    if (threads < 1) throw Error("threads: must be >= 1, got " + std::to_string(threads));
    Array a = Array::ensure(plans_arg);
    if (!a) {
      PyErr_Clear();
      throw Error("plans: expected a (B, 8, 3) float64 array of B plans");
    }
    if (a.ndim() != 3 || a.shape(1) != kNavsimPoses || a.shape(2) != 3) {
      std::string shape;
      for (pyb::ssize_t i = 0; i < a.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape(i));
      throw Error("plans: expected a (B, 8, 3) float64 array of B plans, got shape (" + shape + ")");
    }
    std::vector<std::vector<Pose2>> plans(static_cast<size_t>(a.shape(0)));
    for (pyb::ssize_t b = 0; b < a.shape(0); ++b) {
      const pyb::array view = a[pyb::int_(b)];
      plans[static_cast<size_t>(b)] = PosesFromArray(view, "plans[" + std::to_string(b) + "]", kNavsimPoses);
    }
    std::vector<eval::SubScores> scores(plans.size());
    {
      pyb::gil_scoped_release release;
      std::atomic<size_t> next{0};
      std::exception_ptr error;
      std::mutex error_mutex;
      const auto work = [&] {
        for (size_t i = next++; i < plans.size(); i = next++) {
          try {
            scores[i] = evaluator_->Evaluate(plans[i]);
          } catch (...) {
            const std::lock_guard<std::mutex> lock(error_mutex);
            if (!error) error = std::current_exception();
          }
        }
      };
      std::vector<std::thread> pool;
      for (int t = 1; t < threads && static_cast<size_t>(t) < plans.size(); ++t) pool.emplace_back(work);
      work();
      for (auto& t : pool) t.join();
      if (error) std::rethrow_exception(error);
    }
    pyb::list out;
    for (const auto& s : scores) out.append(SubScoresDict(s, extended_));
    return out;
  }

  [[nodiscard]] const Scene& GetScene() const { return *scene_; }
  [[nodiscard]] pyb::array_t<double> PdmClosed() const {
    return RowsToArray<3>(evaluator_->PdmClosedStates(), [](const eval::EgoState& e) {
      return std::array<double, 3>{e.x, e.y, e.heading};
    });
  }
  [[nodiscard]] pyb::array_t<double> Centerline() const {
    return PointsToArray(evaluator_->GetCenterline().path.Points());
  }

 private:
  std::unique_ptr<Scene> scene_;
  bool extended_;
  std::unique_ptr<eval::SceneEvaluator> evaluator_;
};

constexpr const char* kScoreDoc =
    "Returns a dict of every sub-score: nc, dac, ddc, ttc, ep, comfort, progress_m (raw progress, m), pdms (v1.1: "
    "NC DAC (5 TTC + 5 EP + 2 C) / 12); with extended=True also tlc, lk, hc, ddc_v2, ep_v2, ttc_v2, epdms; "
    "collision_step and ttc_step (first step, -1 when none); comfort_detail ({check: {pass, extreme}}); and "
    "reasons: {sub-score: why it is below 1}.";

}  // namespace

void BindPdms(pyb::module_& m) {
  pyb::class_<Evaluator>(m, "PdmsEvaluator",
                         "NAVSIM's PDM Score on one scene (core/eval/pdms.h): the map, the log-replay observation, "
                         "the centreline and the PDM-Closed reference are built once; score() and score_batch() "
                         "then score plans of 8 poses (t = 0.5 .. 4.0 s, ego rear axle, scene frame) exactly as "
                         "`rewam eval --plans` does. Thread-safe; the GIL is released while scoring.")
      .def(pyb::init<const Scene&, bool, const std::string&, const std::string&>(), pyb::arg("scene"), pyb::kw_only(),
           pyb::arg("extended") = false, pyb::arg("lqr_jerk") = "navsim", pyb::arg("agent_rate") = "10",
           "extended: also NAVSIM v2's EPDMS. lqr_jerk: 'navsim' (the jerk matrix NAVSIM executes) or 'intended'. "
           "agent_rate: '10' (every logged agent state) or '2' (NAVSIM's 2 Hz frames).")
      .def("score", &Evaluator::Score, pyb::arg("plan"),
           (std::string("Scores one plan, an (8, 3) float64 array of (x, y, heading). ") + kScoreDoc).c_str())
      .def("score_batch", &Evaluator::ScoreBatch, pyb::arg("plans"), pyb::kw_only(), pyb::arg("threads") = 1,
           (std::string("Scores B plans, a (B, 8, 3) float64 array, each on its own (as score() does, against "
                        "PDM-Closed), on `threads` threads; returns a list of B dicts. ") +
            kScoreDoc)
               .c_str())
      .def_property_readonly("scene", &Evaluator::GetScene, pyb::return_value_policy::reference_internal)
      .def_property_readonly("pdm_closed", &Evaluator::PdmClosed,
                             "(41, 3) float64: PDM-Closed's simulated reference (x, y, heading) at 0.1 s.")
      .def_property_readonly("centerline", &Evaluator::Centerline, "(N, 2) float64: the ego-progress path.");

  m.def(
      "score",
      [](const Scene& scene, const pyb::object& plan, bool extended, const std::string& lqr_jerk,
         const std::string& agent_rate) -> pyb::object {
        const Evaluator evaluator(scene, extended, lqr_jerk, agent_rate);
        const Array a = Array::ensure(plan);
        if (a && a.ndim() == 3) return evaluator.ScoreBatch(plan, 1);
        if (!a) PyErr_Clear();
        return evaluator.Score(plan);
      },
      pyb::arg("scene"), pyb::arg("plan"), pyb::kw_only(), pyb::arg("extended") = false,
      pyb::arg("lqr_jerk") = "navsim", pyb::arg("agent_rate") = "10",
      (std::string("The PDM Score of a plan ((8, 3) float64: a dict) or a batch of plans ((B, 8, 3): a list of "
                   "dicts) on a scene; builds a PdmsEvaluator (reuse one to score many plans on a scene). ") +
       kScoreDoc)
          .c_str());
}

}  // namespace rewam::py
