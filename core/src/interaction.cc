#include "rewam/core/interaction.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "rewam/core/angles.h"

namespace rewam {

const char* ToString(InteractionGroup group) {
  switch (group) {
    case InteractionGroup::kNone:
      return "None";
    case InteractionGroup::kWeak:
      return "Weak";
    case InteractionGroup::kMedium:
      return "Medium";
    case InteractionGroup::kStrong:
      return "Strong";
    case InteractionGroup::kCritical:
      return "Critical";
  }
  return "?";
}

InteractionGroup GroupOf(double score) {
  for (size_t g = 0; g < kGroupUpperBounds.size(); ++g)
    if (score <= kGroupUpperBounds[g] + kRampTolerance) return static_cast<InteractionGroup>(g);
  return InteractionGroup::kCritical;
}

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

double Ramp(double x, double lo, double hi) {
  if (x >= hi - kRampTolerance) return 0.0;
  if (x <= lo + kRampTolerance) return 1.0;
  return (hi - x) / (hi - lo);
}

struct Box {
  std::array<Vec2, 4> corners;
  Vec2 center;
  double radius;  // half diagonal
  double heading;
};

Box MakeBox(const OrientedBox& b) {
  return {b.Corners(), b.center.Position(), 0.5 * std::hypot(b.length, b.width), b.center.heading};
}

Box Translated(const Box& b, const Vec2& d) {
  Box out = b;
  for (auto& c : out.corners) c += d;
  out.center += d;
  return out;
}

// Separating axes for two convex quadrilaterals (hand-written: called ~10^4 times per scene; the convex
// quadrilateral case needs only the 4 edge normals of each, no general polygon machinery).
bool Overlap(const Box& a, const Box& b) {
  if ((a.center - b.center).norm() > a.radius + b.radius) return false;
  for (const Box* p : {&a, &b}) {
    for (int e = 0; e < 2; ++e) {
      const Vec2 edge = p->corners[static_cast<size_t>(e + 1)] - p->corners[static_cast<size_t>(e)];
      const Vec2 axis(-edge.y(), edge.x());
      double amin = kInf, amax = -kInf, bmin = kInf, bmax = -kInf;
      for (const Vec2& c : a.corners) amin = std::min(amin, c.dot(axis)), amax = std::max(amax, c.dot(axis));
      for (const Vec2& c : b.corners) bmin = std::min(bmin, c.dot(axis)), bmax = std::max(bmax, c.dot(axis));
      if (amax < bmin || bmax < amin) return false;
    }
  }
  return true;
}

double Distance(const Box& a, const Box& b) {
  if (Overlap(a, b)) return 0.0;
  double d = kInf;
  for (size_t i = 0; i < 4; ++i) {
    for (size_t j = 0; j < 4; ++j) {
      d = std::min(d, PointSegmentDistance(a.corners[i], b.corners[j], b.corners[(j + 1) % 4]));
      d = std::min(d, PointSegmentDistance(b.corners[i], a.corners[j], a.corners[(j + 1) % 4]));
    }
  }
  return d;
}

struct TimedBoxes {
  std::vector<double> t;
  std::vector<Box> boxes;
};

// The agent's states within [0, horizon] interpolated at the ego's times (no extrapolation).
TimedBoxes AgentAt(const Agent& a, const std::vector<double>& times) {
  std::vector<const ObjectState*> states;
  for (const auto* list : {&a.history, &a.future})
    for (const auto& s : *list)
      if (s.t >= -1e-9) states.push_back(&s);
  TimedBoxes out;
  if (states.empty()) return out;
  size_t j = 0;
  for (double t : times) {
    if (t < states.front()->t - 1e-9 || t > states.back()->t + 1e-9) continue;
    while (j + 1 < states.size() && states[j + 1]->t < t - 1e-9) ++j;
    const ObjectState& s0 = *states[j];
    Pose2 p = s0.pose;
    if (j + 1 < states.size() && t > s0.t + 1e-9) {
      const ObjectState& s1 = *states[j + 1];
      const double f = std::clamp((t - s0.t) / (s1.t - s0.t), 0.0, 1.0);
      p = {s0.pose.x + f * (s1.pose.x - s0.pose.x), s0.pose.y + f * (s1.pose.y - s0.pose.y),
           InterpolateAngle(s0.pose.heading, s1.pose.heading, f)};
    }
    out.t.push_back(t);
    out.boxes.push_back(MakeBox({p, a.length, a.width}));
  }
  return out;
}

AgentInteraction Score(const Scene& scene, const TimedBoxes& ego, const Agent& agent) {
  AgentInteraction r;
  r.agent_id = agent.id;
  const TimedBoxes other = AgentAt(agent, ego.t);
  // PET over all pairs of times.
  for (size_t i = 0; i < ego.t.size(); ++i) {
    for (size_t j = 0; j < other.t.size(); ++j) {
      const double dt = std::abs(ego.t[i] - other.t[j]);
      if (dt >= r.pet) continue;
      if (!Overlap(ego.boxes[i], other.boxes[j])) continue;
      r.pet = dt;
      r.pet_aligned = std::abs(AngleDiff(ego.boxes[i].heading, other.boxes[j].heading)) < kAlignedHeading;
    }
  }
  // Minimum distance at equal times (both lists share the ego's times).
  size_t i = 0;
  for (size_t j = 0; j < other.t.size(); ++j) {
    while (i < ego.t.size() && ego.t[i] < other.t[j] - 1e-9) ++i;
    if (i < ego.t.size()) r.min_distance = std::min(r.min_distance, Distance(ego.boxes[i], other.boxes[j]));
  }
  // TTC at t = 0 under constant velocity.
  if (agent.PresentAtZero() && !scene.ego.history.empty()) {
    const ObjectState& e = scene.ego.Current();
    Vec2 ve(e.vx, e.vy);
    if (!(ve.norm() > 1e-9)) ve = scene.ego.speed * e.pose.Direction();
    const ObjectState& s = agent.history.back();
    const Vec2 va(s.vx, s.vy);
    const Box eb = MakeBox(scene.ego.vehicle.BoxAt(e.pose)), ab = MakeBox(agent.BoxAt(s));
    const int steps = static_cast<int>(std::lround(kTtcHorizon / kTtcStep));
    for (int k = 0; k <= steps; ++k) {
      const double t = k * kTtcStep;
      if (Overlap(Translated(eb, ve * t), Translated(ab, va * t))) {
        r.ttc = t;
        break;
      }
    }
  }
  r.pet_part = r.pet_aligned ? AlignedPetPart(r.pet) : Ramp(r.pet, kPetCrossingLo, kPetCrossingHi);
  r.ttc_part = Ramp(r.ttc, kTtcLo, kTtcHi);
  const bool conflict = std::isfinite(r.pet) || std::isfinite(r.ttc);
  r.dist_part = conflict ? Ramp(r.min_distance, 0.0, kDistHi) : 0.0;
  r.score = 1.0 - (1.0 - r.pet_part) * (1.0 - r.ttc_part) * (1.0 - r.dist_part);
  return r;
}

}  // namespace

double AlignedPetPart(double pet) {
  const double knee = Ramp(kPetAlignedKnee, kPetAlignedLo, kPetAlignedHi);  // 0.7 / 1.7
  if (pet >= kPetAlignedKnee) return Ramp(pet, kPetAlignedLo, kPetAlignedHi);
  if (pet >= kPetAlignedCritical)
    return knee + (0.5 - knee) * (kPetAlignedKnee - pet) / (kPetAlignedKnee - kPetAlignedCritical);
  return 0.5 + 0.5 * Ramp(pet, kPetAlignedLo, kPetAlignedCritical);
}

InteractionScore ScoreInteraction(const Scene& scene) {
  InteractionScore out;
  TimedBoxes ego;
  if (!scene.ego.history.empty()) {
    const ObjectState& c = scene.ego.Current();
    ego.t.push_back(c.t);
    ego.boxes.push_back(MakeBox(scene.ego.vehicle.BoxAt(c.pose)));
  }
  for (const auto& s : scene.ego.future) {
    if (s.t > kInteractionHorizon + 1e-9) break;
    ego.t.push_back(s.t);
    ego.boxes.push_back(MakeBox(scene.ego.vehicle.BoxAt(s.pose)));
  }
  for (const Agent& a : scene.agents) {
    out.agents.push_back(Score(scene, ego, a));
    const AgentInteraction& r = out.agents.back();
    if (r.score > out.strongest.score ||
        (r.score == out.strongest.score && r.score > 0 && r.agent_id < out.strongest.agent_id))
      out.strongest = r;
  }
  out.score = out.strongest.score;
  out.group = GroupOf(out.score);
  return out;
}

std::int64_t IntensityTally::Total() const {
  std::int64_t n = 0;
  for (auto c : counts_) n += c;
  return n;
}

std::array<double, kNumInteractionGroups> IntensityTally::Shares() const {
  std::array<double, kNumInteractionGroups> s{};
  const std::int64_t n = Total();
  if (n == 0) return s;
  for (size_t g = 0; g < s.size(); ++g) s[g] = static_cast<double>(counts_[g]) / static_cast<double>(n);
  return s;
}

std::string IntensityTally::Format() const {
  std::string out;
  const auto shares = Shares();
  for (size_t g = 0; g < shares.size(); ++g) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%s%s %.1f%% (%lld)", g ? ", " : "",
                  ToString(static_cast<InteractionGroup>(g)), 100.0 * shares[g],
                  static_cast<long long>(counts_[g]));
    out += buf;
  }
  return out;
}

IntensityTally TallyInteraction(const std::vector<Scene>& scenes) {
  IntensityTally t;
  for (const Scene& s : scenes) t.Add(ScoreInteraction(s).group);
  return t;
}

}  // namespace rewam
