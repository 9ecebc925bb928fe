// Edge models: learned from a laser profile (the one given, or the scanner's latest) and a
// region of it, stored with their parameters (JSON) and the sample profile, and located in
// profiles (docs/teaching.md "Edge models").

#include <cmath>

#include <fmt/chrono.h>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/teaching/edge_model_store.h"

namespace cellsrv {

namespace {

// The profile a request names, or the scanner's latest (NOT_FOUND NO_PROFILE before the first).
Profile ProfileOf(const std::optional<Profile>& given, const Profile& latest) {
  if (given) {
    if (given->valid.size() != given->size() || given->intensity.size() != given->size()) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_PROFILE",
                  fmt::format("the profile has {} points, {} valid flags and {} intensities; "
                              "they must be as many",
                              given->size(), given->valid.size(), given->intensity.size()),
                  "profile");
    }
    return *given;
  }
  if (latest.sequence == 0) {
    throw Error(ErrorCode::kNotFound, "NO_PROFILE",
                "the scanner has not exposed a profile yet; start it (StartProfileScanner) or "
                "trigger one (TriggerProfile), or give the profile");
  }
  return latest;
}

}  // namespace

EdgeModelRecord Cell::CreateEdgeModel(const CreateEdgeModelRequest& request) {
  if (!(std::isfinite(request.region_y_min_mm) && std::isfinite(request.region_y_max_mm) &&
        request.region_y_max_mm > request.region_y_min_mm)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_REGION",
                fmt::format("the region must be finite with region_y_max_mm > region_y_min_mm, "
                            "got [{}, {}]",
                            request.region_y_min_mm, request.region_y_max_mm),
                "region_y_max_mm");
  }
  if (!request.edge_model_id.empty() && !storage::IsValidResourceId(request.edge_model_id)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_ID",
                fmt::format("edge_model_id \"{}\" must match [a-z][a-z0-9-]{{0,62}}",
                            request.edge_model_id),
                "edge_model_id");
  }
  const Profile sample = ProfileOf(request.profile, LatestProfile());
  const teaching::EdgeLearnResult learned = teaching::LearnEdgeModel(
      sample, teaching::ProfileRegion::YRange(request.region_y_min_mm, request.region_y_max_mm),
      request.type);
  if (!learned.ok()) {
    const bool bad_input = learned.status == teaching::EdgeStatus::kInvalidInput;
    throw Error(bad_input ? ErrorCode::kInvalidArgument : ErrorCode::kFailedPrecondition,
                bad_input ? "INVALID_PROFILE" : "FEATURE_NOT_LEARNED",
                fmt::format("no {} edge model could be learned from profile {} in y [{}, {}] mm: "
                            "{} ({})",
                            teaching::EdgeTypeName(request.type), sample.sequence,
                            request.region_y_min_mm, request.region_y_max_mm,
                            teaching::ToString(learned.status), learned.failure_message),
                bad_input ? "profile" : "region_y_min_mm");
  }
  storage::EdgeModel record;
  record.display_name = request.display_name;
  record.parameters_json = teaching::EdgeModelToJson(learned.model);
  record.sample_profile = teaching::SerializeProfile(sample);
  record.produced_by = fmt::format(
      "TeachingService.CreateEdgeModel: {} in y [{}, {}] mm of {}",
      teaching::EdgeTypeName(request.type), request.region_y_min_mm, request.region_y_max_mm,
      request.profile ? "a given profile" : fmt::format("profile {}", sample.sequence));
  storage::EdgeModel stored = WithDatabase([&](storage::Database& db) {
    storage::EdgeModelRepository models(db);
    // A given id is checked by the repository (its reasons); an empty one is generated.
    record.id = request.edge_model_id;
    if (record.id.empty()) {
      const auto taken = [&](const std::string& id) {
        try {
          models.Get(id);
          return true;
        } catch (const storage::NotFoundError&) {
          return false;
        }
      };
      record.id = internal::NewResourceId("edge", "", "edge_model_id", "edgeModels",
                                          "EDGE_MODEL_EXISTS", "choose another id", taken);
    }
    if (record.display_name.empty()) record.display_name = record.id;
    return models.Create(record);
  });
  spdlog::info("stored edgeModels/{} ({})", stored.id, teaching::EdgeTypeName(request.type));
  return {std::move(stored), learned.model, sample};
}

EdgeModelRecord Cell::GetEdgeModel(const std::string& id) {
  storage::EdgeModel stored =
      WithDatabase([&](storage::Database& db) { return storage::EdgeModelRepository(db).Get(id); });
  const teaching::EdgeModelParseResult parsed = teaching::EdgeModelFromJson(stored.parameters_json);
  if (!parsed.ok()) {
    throw Error(
        ErrorCode::kInternal, "EDGE_MODEL_CORRUPT",
        fmt::format("edgeModels/{} is stored but cannot be read: {}", id, parsed.failure_message));
  }
  Profile sample;
  if (!stored.sample_profile.empty()) {
    try {
      sample = teaching::DeserializeProfile(stored.sample_profile);
    } catch (const std::invalid_argument& e) {
      throw Error(
          ErrorCode::kInternal, "EDGE_MODEL_CORRUPT",
          fmt::format("edgeModels/{}: its sample profile cannot be read: {}", id, e.what()));
    }
  }
  return {std::move(stored), parsed.model, std::move(sample)};
}

LocateEdgeResult Cell::LocateEdge(const LocateEdgeRequest& request) {
  const EdgeModelRecord model = GetEdgeModel(request.edge_model_id);
  teaching::EdgeSettings settings;
  if (request.search_y_min_mm || request.search_y_max_mm) {
    settings.search_y_min_mm = request.search_y_min_mm.value_or(settings.search_y_min_mm);
    settings.search_y_max_mm = request.search_y_max_mm.value_or(settings.search_y_max_mm);
    if (!(settings.search_y_max_mm > settings.search_y_min_mm) ||
        std::isnan(settings.search_y_min_mm) || std::isnan(settings.search_y_max_mm)) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_SEARCH_WINDOW",
                  fmt::format("search_y_max_mm must be above search_y_min_mm, got [{}, {}]",
                              settings.search_y_min_mm, settings.search_y_max_mm),
                  "search_y_max_mm");
    }
  }
  const Profile profile = ProfileOf(request.profile, LatestProfile());
  LocateEdgeResult result;
  result.profile_sequence = profile.sequence;
  result.located = teaching::LocateEdge(model.model, profile, settings);
  if (result.located.status == teaching::EdgeStatus::kInvalidInput) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_PROFILE",
                fmt::format("profile {}: {}", profile.sequence, result.located.failure_message),
                "profile");
  }
  if (result.located.status == teaching::EdgeStatus::kInvalidSettings ||
      result.located.status == teaching::EdgeStatus::kInvalidModel) {
    throw Error(ErrorCode::kInternal, "EDGE_LOCATE_FAILED", result.located.failure_message);
  }
  return result;
}

}  // namespace cellsrv
