// rewam/core/scene_io.h: the versioned JSON form of a scene and JSON Lines datasets.
//
// A scene is one JSON object {"schema": "rewam.scene", "version": 1, "id": ..., "ego": ..., "agents": [...],
// "map": ..., "route": ..., "provenance": ...}; docs/scene-format.md describes every field. A dataset is a file of
// scenes, one JSON object per line (JSON Lines). Numbers are written with 17 significant digits, so reading back
// what was written gives the same doubles (lossless round trip); unknown values (NaN) are written as null.
// Reading validates: malformed JSON, a missing field, a wrong type, NaN, an unknown schema version or a degenerate
// polygon raise rewam::Error naming the file, the line, the scene and the field.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "rewam/core/scene.h"

namespace rewam {

[[nodiscard]] std::string SceneToJson(const Scene& scene, bool pretty = false);
// `where` prefixes error messages (for example "scenes.jsonl:12").
[[nodiscard]] Scene SceneFromJson(const std::string& text, const std::string& where = "scene");

// Writes atomically: to a temporary file next to `path`, renamed over it only when complete.
void WriteScenes(const std::string& path, const std::vector<Scene>& scenes);
[[nodiscard]] std::vector<Scene> ReadScenes(const std::string& path);
// Streams a dataset one scene at a time; the callback returns false to stop early.
void ForEachScene(const std::string& path, const std::function<bool(Scene&&)>& callback);
// Reads the one scene with the given id; throws rewam::Error when it is not in the file.
[[nodiscard]] Scene ReadScene(const std::string& path, const std::string& id);

// Writes text to `path` atomically (temporary file and rename); throws rewam::Error on failure.
void WriteFileAtomically(const std::string& path, const std::string& content);
[[nodiscard]] std::string ReadFile(const std::string& path);

}  // namespace rewam
