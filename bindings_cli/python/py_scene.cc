// bindings_cli/python/py_scene.cc: scenes (scene.h, scene_io.h, commonroad.h) as Python objects with NumPy views.
#include <cmath>

#include "bindings.h"
#include "rewam/core/commonroad.h"
#include "rewam/core/error.h"
#include "rewam/core/scene_io.h"

namespace rewam::py {
namespace {

constexpr const char* kStateColumns = "columns t, x, y, heading, vx, vy, acceleration (NaN when unknown)";

pyb::dict VehicleDict(const VehicleParameters& v) {
  pyb::dict d;
  d["length"] = v.length;
  d["width"] = v.width;
  d["rear_length"] = v.rear_length;
  d["wheel_base"] = v.wheel_base;
  d["max_steering"] = v.max_steering;
  return d;
}

// The agents with a state logged at time t (within 1e-6 s): their ids and (A, 7) rows x, y, heading, vx, vy, length,
// width.
pyb::tuple AgentsAt(const Scene& scene, double t) {
  std::vector<std::string> ids;
  std::vector<std::array<double, 7>> rows;
  for (const Agent& a : scene.agents) {
    for (const auto* list : {&a.history, &a.future})
      for (const ObjectState& s : *list)
        if (std::abs(s.t - t) <= 1e-6 && (ids.empty() || ids.back() != a.id)) {
          ids.push_back(a.id);
          rows.push_back({s.pose.x, s.pose.y, s.pose.heading, s.vx, s.vy, a.length, a.width});
        }
  }
  const auto arr = RowsToArray<7>(rows, [](const std::array<double, 7>& r) { return r; });
  return pyb::make_tuple(ids, arr);
}

}  // namespace

void BindScenes(pyb::module_& m) {
  pyb::class_<Ego>(m, "Ego", "The ego vehicle of a scene: its logged past, current state and (when known) future.")
      .def_property_readonly("history", [](const Ego& e) { return StatesToArray(e.history); },
                             (std::string("(4, 7) float64: the frames t = -1.5 .. 0 s at 2 Hz, rear axle; ") +
                              kStateColumns)
                                 .c_str())
      .def_property_readonly("future", [](const Ego& e) { return StatesToArray(e.future); },
                             (std::string("(N, 7) float64: the logged future (t > 0, 10 Hz), empty when unknown; ") +
                              kStateColumns)
                                 .c_str())
      .def_property_readonly(
          "current",
          [](const Ego& e) {
            const ObjectState& s = e.Current();
            pyb::array_t<double> a(7);
            auto w = a.mutable_unchecked<1>();
            const double v[7] = {s.t, s.pose.x, s.pose.y, s.pose.heading, s.vx, s.vy, s.acceleration};
            for (pyb::ssize_t i = 0; i < 7; ++i) w(i) = v[i];
            return a;
          },
          (std::string("(7,) float64: the state at t = 0 (the scene frame's origin); ") + kStateColumns).c_str())
      .def_readonly("speed", &Ego::speed, "Current speed, m/s.")
      .def_readonly("acceleration", &Ego::acceleration, "Current longitudinal acceleration, m/s^2.")
      .def_readonly("yaw_rate", &Ego::yaw_rate, "Current yaw rate, rad/s (NaN when unknown).")
      .def_property_readonly("vehicle", [](const Ego& e) { return VehicleDict(e.vehicle); },
                             "Vehicle parameters: length, width, rear_length, wheel_base (m), max_steering (rad).")
      .def_property_readonly(
          "ground_truth",
          [](const Ego& e) -> pyb::object {
            if (!e.HasFuture()) return pyb::none();
            return PosesToArray(ToNavsimPoses(e.FutureTrajectory()));
          },
          "(8, 3) float64: the logged future at t = 0.5 .. 4.0 s as NAVSIM poses (x, y, heading), or None.");

  pyb::class_<Agent>(m, "Agent", "Another traffic participant: box-centre states, size and type.")
      .def_readonly("id", &Agent::id)
      .def_property_readonly("type", [](const Agent& a) { return std::string(ToString(a.type)); },
                             "'vehicle', 'pedestrian', 'bicycle' or 'static_object'.")
      .def_readonly("length", &Agent::length, "Box length, m.")
      .def_readonly("width", &Agent::width, "Box width, m.")
      .def_property_readonly("present_at_zero", &Agent::PresentAtZero, "True when the agent has a state at t = 0.")
      .def_property_readonly("history", [](const Agent& a) { return StatesToArray(a.history); },
                             (std::string("(N, 7) float64: states at t <= 0 (box centre); ") + kStateColumns).c_str())
      .def_property_readonly("future", [](const Agent& a) { return StatesToArray(a.future); },
                             (std::string("(N, 7) float64: logged states at t > 0 (box centre); ") + kStateColumns)
                                 .c_str())
      .def("__repr__", [](const Agent& a) {
        return "<rewam.Agent '" + a.id + "' " + ToString(a.type) + " " + std::to_string(a.length) + " x " +
               std::to_string(a.width) + " m>";
      });

  pyb::class_<Lane>(m, "Lane", "A lane of the map: centreline and bounds in the driving direction.")
      .def_readonly("id", &Lane::id)
      .def_property_readonly("centerline", [](const Lane& l) { return PointsToArray(l.centerline.Points()); },
                             "(N, 2) float64, scene frame.")
      .def_property_readonly("left_boundary", [](const Lane& l) { return PointsToArray(l.left_boundary.Points()); },
                             "(N, 2) float64.")
      .def_property_readonly("right_boundary", [](const Lane& l) { return PointsToArray(l.right_boundary.Points()); },
                             "(N, 2) float64.")
      .def_property_readonly("outline", [](const Lane& l) { return PointsToArray(l.Outline()); },
                             "(N, 2) float64: left boundary then the reversed right boundary.")
      .def_readonly("speed_limit", &Lane::speed_limit, "m/s, NaN when unknown.")
      .def_readonly("predecessors", &Lane::predecessors)
      .def_readonly("successors", &Lane::successors)
      .def_readonly("in_intersection", &Lane::in_intersection);

  pyb::class_<MapArea>(m, "MapArea", "A map polygon: roadblock, intersection or carpark (drivable) or crosswalk.")
      .def_readonly("id", &MapArea::id)
      .def_property_readonly("type", [](const MapArea& a) { return std::string(ToString(a.type)); })
      .def_property_readonly("drivable", [](const MapArea& a) { return IsDrivable(a.type); })
      .def_property_readonly("polygon", [](const MapArea& a) { return PointsToArray(a.polygon.Ring()); },
                             "(N, 2) float64: the ring, counter-clockwise, without the closing vertex.")
      .def_readonly("lane_ids", &MapArea::lane_ids);

  pyb::class_<Map>(m, "Map", "The scene's map: lanes and areas, in the scene frame.")
      .def_readonly("lanes", &Map::lanes)
      .def_readonly("areas", &Map::areas)
      .def(
          "in_drivable_area",
          [](const Map& map, const pyb::object& points) {
            const Array a = CheckedMatrix(points, 2, "points");
            pyb::array_t<bool> out(a.shape(0));
            auto w = out.mutable_unchecked<1>();
            for (pyb::ssize_t i = 0; i < a.shape(0); ++i)
              w(i) = map.InDrivableArea(Vec2(a.data()[2 * i], a.data()[2 * i + 1]));
            return out;
          },
          pyb::arg("points"), "(N,) bool: each (N, 2) point strictly inside a drivable area polygon.");

  pyb::class_<Scene>(m, "Scene",
                     "One planning instant (docs/scene-format.md). Every coordinate is in the ego's rear-axle frame "
                     "at t = 0 (x forward, y left, radians); agents are box centres. Copies of the arrays are "
                     "returned; a Scene is read-only from Python.")
      .def_static(
          "from_json", [](const std::string& text) { return SceneFromJson(text, "scene"); }, pyb::arg("text"),
          "Parses one scene from its JSON form (validated: rewam.Error names the field).")
      .def("to_json", &SceneToJson, pyb::arg("pretty") = false, "The versioned JSON form (lossless).")
      .def_readonly("id", &Scene::id)
      .def_readonly("ego", &Scene::ego)
      .def_readonly("agents", &Scene::agents, "Agents, nearest first.")
      .def_readonly("map", &Scene::map)
      .def_property_readonly("route", [](const Scene& s) { return s.route.lane_ids; }, "Route lane ids, in order.")
      .def_property_readonly("command", [](const Scene& s) { return std::string(ToString(s.route.command)); },
                             "'left', 'straight' or 'right'.")
      .def_property_readonly(
          "provenance",
          [](const Scene& s) {
            const Provenance& p = s.provenance;
            pyb::dict d;
            d["dataset"] = p.dataset;
            d["source"] = p.source;
            d["ego_id"] = p.ego_id;
            d["time_step"] = p.time_step;
            d["time_step_size"] = p.time_step_size;
            d["origin"] = pyb::make_tuple(p.origin.x, p.origin.y, p.origin.heading);
            d["family"] = p.family;
            d["tags"] = p.tags;
            return d;
          },
          "Where the scene comes from: dataset, source file, ego id, time step, global origin pose, tags.")
      .def("agents_at", &AgentsAt, pyb::arg("t") = 0.0,
           "(ids, states): the agents with a state logged at time t (s), and an (A, 7) float64 array of rows x, y, "
           "heading, vx, vy, length, width (box centres, scene frame).")
      .def("validate", &ValidateScene, "Every problem found, each naming the field; empty when valid.")
      .def("__repr__", [](const Scene& s) {
        return "<rewam.Scene '" + s.id + "': " + std::to_string(s.agents.size()) + " agents, " +
               std::to_string(s.map.lanes.size()) + " lanes>";
      });

  m.def("read_scenes", &ReadScenes, pyb::arg("path"),
        "Reads a JSON Lines scene dataset (validated; rewam.Error names the file, line, scene and field).");
  m.def("read_scene", &ReadScene, pyb::arg("path"), pyb::arg("id"), "Reads the one scene with this id.");
  m.def(
      "write_scenes",
      [](const std::string& path, const std::vector<Scene>& scenes) { WriteScenes(path, scenes); },
      pyb::arg("path"), pyb::arg("scenes"), "Writes scenes as JSON Lines, atomically (lossless round trip).");
  const CutOptions cut;
  m.def(
      "import_commonroad",
      [](const std::string& path, double stride, double min_future, double agent_radius, double map_radius,
         int max_scenes) {
        CutOptions o;
        o.stride = stride;
        o.min_future = min_future;
        o.agent_radius = agent_radius;
        o.map_radius = map_radius;
        o.max_scenes = max_scenes;
        o.Validate();
        std::vector<Scene> scenes;
        {
          pyb::gil_scoped_release release;
          const CommonRoadRecording rec = ReadCommonRoad(path);
          CutReport report;
          scenes = CutScenes(rec, o, &report);
          if (scenes.empty()) throw Error(path + ": no scene cut: " + report.no_scene_reason);
        }
        return scenes;
      },
      pyb::arg("path"), pyb::kw_only(), pyb::arg("stride") = cut.stride, pyb::arg("min_future") = cut.min_future,
      pyb::arg("agent_radius") = cut.agent_radius, pyb::arg("map_radius") = cut.map_radius,
      pyb::arg("max_scenes") = cut.max_scenes,
      "Reads a CommonRoad XML recording (2020a or 2018b) and cuts scenes from it, as `rewam data` does: one every "
      "`stride` s per vehicle with 1.5 s of past and `min_future` s of future; agents within `agent_radius` m, map "
      "within `map_radius` m; `max_scenes` 0 = all. rewam.Error for malformed XML (naming the element) or when no "
      "scene can be cut (naming why).");
}

}  // namespace rewam::py
