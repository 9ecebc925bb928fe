#pragma once

// The stored forms of an edge model and of its sample profile (storage::EdgeModel's
// parameters_json and sample_profile): the model as a JSON document that keeps every value
// exactly (doubles with 17 significant digits) and reads in SQL with json_extract
// (`$.type`, `$.fillet_radius_mm`, ...), the profile as a compact little-endian blob.

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "cellsrv/drivers/profile_scanner.h"
#include "cellsrv/teaching/edge_model.h"

namespace cellsrv::teaching {

/// The model as JSON: {"version": 1, "type": "fillet", "num_faces", "feature_vertex",
/// "turn_rad": [...], "inner_length_mm": [...], "min_outer_length_mm", "fillet_radius_mm",
/// "height_mm", "width_mm", "sample_point_mm": [y, z], "sample_orientation_rad",
/// "sample_noise_mm", "feature_angle_deg", "convex"} (the last two for readers, ignored when
/// parsed).
std::string EdgeModelToJson(const EdgeModel& model);

/// Parses EdgeModelToJson's form; kInvalidModel with the key when a key is missing, of the
/// wrong type, or the model is inconsistent (ValidateEdgeModel). Never throws.
EdgeModelParseResult EdgeModelFromJson(std::string_view json);

/// lower-case names of the types as the JSON and the clients write them ("corner", "fillet",
/// "step", "groove", "lap").
std::string_view EdgeTypeName(EdgeType type);

/// A profile as a blob: magic "CPRF", version 1, the sequence, the exposure times [ns], the point
/// count, then per point y and z (IEEE doubles; NaN where invalid), the valid flag and the
/// intensity (float). Exact.
std::vector<std::uint8_t> SerializeProfile(const Profile& profile);

/// Throws std::invalid_argument for a blob of the wrong magic, version or size.
Profile DeserializeProfile(std::span<const std::uint8_t> blob);

}  // namespace cellsrv::teaching
