// The public side of the synthetic generator: families, scene assembly in the ego frame, physical sanity.
#include <algorithm>
#include <cmath>
#include <sstream>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/synthetic.h"
#include "synthetic/families.h"
#include "synthetic/random.h"
#include "synthetic/sim.h"

namespace rewam {

const char* ToString(SyntheticFamily family) {
  switch (family) {
    case SyntheticFamily::kCarFollowing: return "car_following";
    case SyntheticFamily::kNarrowRoad: return "narrow_road";
    case SyntheticFamily::kUnprotectedLeft: return "unprotected_left";
    case SyntheticFamily::kFourWay: return "four_way";
    case SyntheticFamily::kMerge: return "merge";
    case SyntheticFamily::kPedestrianCrossing: return "pedestrian_crossing";
  }
  return "?";
}

std::array<SyntheticFamily, kNumSyntheticFamilies> AllSyntheticFamilies() {
  return {SyntheticFamily::kCarFollowing, SyntheticFamily::kNarrowRoad,  SyntheticFamily::kUnprotectedLeft,
          SyntheticFamily::kFourWay,      SyntheticFamily::kMerge,       SyntheticFamily::kPedestrianCrossing};
}

SyntheticFamily ParseSyntheticFamily(const std::string& name, const std::string& what) {
  std::string known;
  for (SyntheticFamily f : AllSyntheticFamilies()) {
    if (name == ToString(f)) return f;
    known += (known.empty() ? "" : ", ") + std::string(ToString(f));
  }
  throw Error(what + ": unknown synthetic family '" + name + "' (expected one of " + known + ")");
}

FamilyMix FamilyMix::Default() {
  FamilyMix m;
  // car_following, narrow_road, unprotected_left, four_way, merge, pedestrian_crossing
  m.weights = {0.25, 0.20, 0.10, 0.20, 0.10, 0.15};
  return m;
}

const char* ToString(DropReason reason) {
  switch (reason) {
    case DropReason::kCollision: return "collision";
    case DropReason::kOffDrivableArea: return "off_drivable_area";
    case DropReason::kComfort: return "comfort";
    case DropReason::kInvalid: return "invalid";
  }
  return "?";
}

std::int64_t GeneratorStats::TotalDropped() const {
  std::int64_t n = 0;
  for (auto d : dropped) n += d;
  return n;
}

// ---- physical sanity --------------------------------------------------------------------------------------------
namespace {

struct Track {
  std::string name;
  bool vehicle = true;     // area and comfort checks apply
  bool is_static = false;  // comfort check does not apply
  std::vector<double> t;
  std::vector<OrientedBox> boxes;
  std::vector<double> speed;
};

SanityResult Fail(DropReason reason, std::string detail) { return {false, reason, std::move(detail)}; }

std::string At(const std::string& name, double t) {
  std::ostringstream os;
  os << name << " at t=" << t;
  return os.str();
}

// pdms.md section 4 by finite differences on the 10 Hz samples with t >= 0.
std::string ComfortProblem(const Track& tr) {
  std::vector<double> t, v, h;
  for (size_t k = 0; k < tr.t.size(); ++k) {
    if (tr.t[k] < -1e-9) continue;
    t.push_back(tr.t[k]);
    v.push_back(tr.speed[k]);
    h.push_back(tr.boxes[k].center.heading);
  }
  if (t.size() < 4) return "";
  h = UnwrapAngles(h);
  const size_t n = t.size();
  std::vector<double> ax(n - 1), yaw(n - 1), lat(n - 1), mag(n - 1);
  for (size_t k = 0; k + 1 < n; ++k) {
    const double dt = t[k + 1] - t[k];
    ax[k] = (v[k + 1] - v[k]) / dt;
    yaw[k] = (h[k + 1] - h[k]) / dt;
    lat[k] = 0.5 * (v[k] + v[k + 1]) * yaw[k];
    mag[k] = std::hypot(ax[k], lat[k]);
  }
  auto bad = [&](const char* what, double value, double lo, double hi, double time) -> std::string {
    if (value > lo && value < hi) return "";
    std::ostringstream os;
    os << tr.name << " " << what << " " << value << " at t=" << time;
    return os.str();
  };
  for (size_t k = 0; k + 1 < n; ++k) {
    for (const std::string& p : {bad("lon accel", ax[k], -4.05, 2.40, t[k]), bad("lat accel", lat[k], -4.89, 4.89, t[k]),
                                 bad("yaw rate", yaw[k], -0.95, 0.95, t[k])})
      if (!p.empty()) return p;
    if (k + 2 < n) {
      const double dt = 0.5 * (t[k + 2] - t[k]);
      for (const std::string& p : {bad("lon jerk", (ax[k + 1] - ax[k]) / dt, -4.13, 4.13, t[k + 1]),
                                   bad("jerk", (mag[k + 1] - mag[k]) / dt, -8.37, 8.37, t[k + 1]),
                                   bad("yaw accel", (yaw[k + 1] - yaw[k]) / dt, -1.93, 1.93, t[k + 1])})
        if (!p.empty()) return p;
    }
  }
  return "";
}

}  // namespace

SanityResult CheckPhysicalSanity(const Scene& scene) {
  std::vector<Track> tracks;
  {
    Track ego;
    ego.name = "ego";
    auto add = [&](const ObjectState& s, double speed) {
      ego.t.push_back(s.t);
      ego.boxes.push_back(scene.ego.vehicle.BoxAt(s.pose));
      ego.speed.push_back(speed);
    };
    for (size_t k = 0; k < scene.ego.history.size(); ++k)
      add(scene.ego.history[k], k + 1 == scene.ego.history.size() ? scene.ego.speed : scene.ego.history[k].Speed());
    for (const auto& s : scene.ego.future) add(s, s.Speed());
    tracks.push_back(std::move(ego));
  }
  for (const Agent& a : scene.agents) {
    Track tr;
    tr.name = "agent '" + a.id + "'";
    tr.vehicle = a.type == AgentType::kVehicle || a.type == AgentType::kStaticObject;
    tr.is_static = a.type == AgentType::kStaticObject;
    for (const auto* list : {&a.history, &a.future})
      for (const auto& s : *list) {
        tr.t.push_back(s.t);
        tr.boxes.push_back(a.BoxAt(s));
        tr.speed.push_back(s.Speed());
      }
    tracks.push_back(std::move(tr));
  }
  // Collisions: every pair at every common time, exactly with rewam::Polygon after a bounding-circle test.
  for (size_t i = 0; i < tracks.size(); ++i) {
    for (size_t j = i + 1; j < tracks.size(); ++j) {
      const Track &a = tracks[i], &b = tracks[j];
      const double reach = 0.5 * (std::hypot(a.boxes.empty() ? 0 : a.boxes[0].length, a.boxes.empty() ? 0 : a.boxes[0].width) +
                                  std::hypot(b.boxes.empty() ? 0 : b.boxes[0].length, b.boxes.empty() ? 0 : b.boxes[0].width));
      size_t l = 0;
      for (size_t k = 0; k < a.t.size(); ++k) {
        while (l < b.t.size() && b.t[l] < a.t[k] - 1e-6) ++l;
        if (l >= b.t.size()) break;
        if (std::abs(b.t[l] - a.t[k]) > 1e-6) continue;
        const Vec2 d = a.boxes[k].center.Position() - b.boxes[l].center.Position();
        if (d.norm() > reach) continue;
        if (Polygon::FromBox(a.boxes[k]).Intersects(Polygon::FromBox(b.boxes[l])))
          return Fail(DropReason::kCollision, At(a.name + " and " + b.name, a.t[k]));
      }
    }
  }
  for (const Track& tr : tracks) {
    if (!tr.vehicle) continue;
    for (size_t k = 0; k < tr.t.size(); ++k)
      for (const Vec2& c : tr.boxes[k].Corners())
        if (!scene.map.InDrivableArea(c)) return Fail(DropReason::kOffDrivableArea, At(tr.name, tr.t[k]));
  }
  for (const Track& tr : tracks) {
    if (!tr.vehicle || tr.is_static) continue;
    if (std::string p = ComfortProblem(tr); !p.empty()) return Fail(DropReason::kComfort, p);
  }
  return {};
}

// ---- scene assembly ---------------------------------------------------------------------------------------------
namespace {

using synthetic::Participant;

constexpr double kSimStart = -2.5, kLogStart = -1.5, kHorizon = 5.0;

ObjectState LocalState(const Pose2& origin, double t, const Pose2& world_pose, double v, double a) {
  ObjectState s;
  s.t = t;
  const Pose2 local = origin.ToLocal(world_pose);
  s.pose = {local.x, local.y, WrapAngle(local.heading)};
  s.vx = v * std::cos(s.pose.heading);
  s.vy = v * std::sin(s.pose.heading);
  s.acceleration = a;
  return s;
}

Polyline LocalLine(const Pose2& origin, const Polyline& line) {
  std::vector<Vec2> pts;
  pts.reserve(line.Size());
  for (const Vec2& p : line.Points()) pts.push_back(origin.PointToLocal(p));
  return Polyline(std::move(pts));
}

Scene Assemble(synthetic::World& world, const synthetic::SimulationResult& sim, const std::string& id) {
  const auto& times = sim.times;
  auto index_of = [&](double t) {
    return static_cast<size_t>(std::lround((t - times.front()) / synthetic::kDt));
  };
  const size_t k0 = index_of(0.0);
  const std::array<double, 4> history_t = {-1.5, -1.0, -0.5, 0.0};

  Scene scene;
  scene.id = id;
  const Participant& ego = world.participants.front();
  VehicleParameters vp = VehicleParameters::Pacifica();
  auto rear_axle = [&](const Participant::State& s) { return vp.RearAxleFromCenter({s.x, s.y, s.heading}); };
  const Pose2 origin = rear_axle(ego.log[k0]);
  scene.ego.vehicle = vp;
  for (double t : history_t) {
    const auto& s = ego.log[index_of(t)];
    scene.ego.history.push_back(LocalState(origin, t, rear_axle(s), s.v, s.a));
  }
  scene.ego.history.back().pose = {0.0, 0.0, 0.0};
  scene.ego.history.back().vx = ego.log[k0].v;
  scene.ego.history.back().vy = 0.0;
  scene.ego.speed = ego.log[k0].v;
  scene.ego.acceleration = ego.log[k0].a;
  scene.ego.yaw_rate = WrapAngle(ego.log[k0 + 1].heading - ego.log[k0 - 1].heading) / (2 * synthetic::kDt);
  for (size_t k = k0 + 1; k < times.size(); ++k) {
    const auto& s = ego.log[k];
    scene.ego.future.push_back(LocalState(origin, std::round(times[k] * 10) / 10, rear_axle(s), s.v, s.a));
  }
  for (size_t i = 1; i < world.participants.size(); ++i) {
    const Participant& p = world.participants[i];
    Agent a;
    a.id = p.id;
    a.type = p.is_static ? AgentType::kStaticObject : p.type;
    a.length = p.length;
    a.width = p.width;
    for (double t : history_t) {
      const auto& s = p.log[index_of(t)];
      a.history.push_back(LocalState(origin, t, {s.x, s.y, s.heading}, s.v, s.a));
    }
    for (size_t k = k0 + 1; k < times.size(); ++k) {
      const auto& s = p.log[k];
      a.future.push_back(LocalState(origin, std::round(times[k] * 10) / 10, {s.x, s.y, s.heading}, s.v, s.a));
    }
    scene.agents.push_back(std::move(a));
  }
  std::stable_sort(scene.agents.begin(), scene.agents.end(), [](const Agent& a, const Agent& b) {
    const double da = a.history.back().pose.Position().norm(), db = b.history.back().pose.Position().norm();
    return da != db ? da < db : a.id < b.id;
  });
  for (const Lane& l : world.map.lanes) {
    Lane m = l;
    m.centerline = LocalLine(origin, l.centerline);
    m.left_boundary = LocalLine(origin, l.left_boundary);
    m.right_boundary = LocalLine(origin, l.right_boundary);
    scene.map.lanes.push_back(std::move(m));
  }
  for (const MapArea& a : world.map.areas) {
    MapArea m = a;
    std::vector<Vec2> ring;
    for (const Vec2& p : a.polygon.Ring()) ring.push_back(origin.PointToLocal(p));
    m.polygon = Polygon(std::move(ring), "area " + a.id);
    scene.map.areas.push_back(std::move(m));
  }
  scene.route.lane_ids = world.route;
  scene.route.command = world.command;
  scene.provenance.dataset = "synthetic";
  scene.provenance.source = "rewam generate";
  scene.provenance.ego_id = "ego";
  scene.provenance.time_step = std::lround((0.0 - kSimStart) / synthetic::kDt);
  scene.provenance.time_step_size = synthetic::kDt;
  scene.provenance.origin = origin;
  scene.provenance.tags = world.tags;
  std::string first;
  for (const auto& f : sim.ego_conflicts) first += (first.empty() ? "" : ",") + f;
  scene.provenance.tags["first_at_conflicts"] = first.empty() ? "none" : first;
  return scene;
}

}  // namespace

SceneGenerator::SceneGenerator(GeneratorOptions options) : options_(std::move(options)) {
  double total = 0;
  for (double w : options_.mix.weights) {
    if (!(w >= 0) || !std::isfinite(w)) throw Error("mix: family weights must be finite and >= 0");
    total += w;
  }
  if (!(total > 0)) throw Error("mix: at least one family weight must be positive");
  if (options_.max_attempts < 1) throw Error("max_attempts: must be >= 1");
}

Scene SceneGenerator::Generate(std::int64_t index) {
  if (index < 0) throw Error("index: must be >= 0");
  const std::uint64_t scene_seed = synthetic::MixSeed(options_.seed, static_cast<std::uint64_t>(index));
  SyntheticFamily family;
  if (options_.family) {
    family = *options_.family;
  } else {
    synthetic::Rng pick(synthetic::MixSeed(scene_seed, 0xFA111));
    family = AllSyntheticFamilies()[static_cast<size_t>(
        pick.Choose({options_.mix.weights.begin(), options_.mix.weights.end()}))];
  }
  const size_t fam = static_cast<size_t>(family);
  char id[96];
  std::snprintf(id, sizeof id, "syn-%s-%llu-%07lld", ToString(family), static_cast<unsigned long long>(options_.seed),
                static_cast<long long>(index));
  for (int attempt = 0; attempt < options_.max_attempts; ++attempt) {
    ++stats_.attempts;
    synthetic::Rng rng(synthetic::MixSeed(scene_seed, static_cast<std::uint64_t>(attempt) + 1));
    Scene scene;
    try {
      synthetic::World world = synthetic::BuildWorld(family, rng);
      const auto sim = synthetic::Simulate(world.participants, kSimStart, kLogStart, kHorizon);
      scene = Assemble(world, sim, id);
    } catch (const Error&) {
      ++stats_.dropped[static_cast<size_t>(DropReason::kInvalid)];
      ++stats_.dropped_per_family[fam][static_cast<size_t>(DropReason::kInvalid)];
      continue;
    }
    scene.provenance.family = ToString(family);
    scene.provenance.tags["seed"] = std::to_string(options_.seed);
    scene.provenance.tags["index"] = std::to_string(index);
    scene.provenance.tags["attempt"] = std::to_string(attempt);
    SanityResult sanity;
    if (!ValidateScene(scene).empty()) {
      sanity = {false, DropReason::kInvalid, ValidateScene(scene).front()};
    } else {
      sanity = CheckPhysicalSanity(scene);
    }
    if (!sanity.ok && options_.keep_dropped) {
      scene.provenance.tags["dropped"] = std::string(ToString(sanity.reason)) + ": " + sanity.detail;
      return scene;
    }
    if (!sanity.ok) {
      ++stats_.dropped[static_cast<size_t>(sanity.reason)];
      ++stats_.dropped_per_family[fam][static_cast<size_t>(sanity.reason)];
      if (stats_.drop_examples.size() < 20)
        stats_.drop_examples.push_back(std::string(ToString(family)) + " " + ToString(sanity.reason) + ": " +
                                       sanity.detail);
      continue;
    }
    ++stats_.generated;
    ++stats_.per_family[fam];
    return scene;
  }
  throw Error(std::string("generate: scene ") + id + " (" + ToString(family) + "): no physically sane scene in " +
              std::to_string(options_.max_attempts) + " attempts");
}

}  // namespace rewam
