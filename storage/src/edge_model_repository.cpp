#include "cellsrv/storage/edge_model_repository.h"

#include <fmt/format.h>

#include "cellsrv/storage/errors.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::StatementUse;
using internal::Translated;

constexpr const char* kColumns =
    "id, display_name, parameters_json, sample_profile, produced_by, create_time_us";

EdgeModel ReadEdgeModel(const SQLite::Statement& s) {
  EdgeModel m;
  m.id = s.getColumn(0).getString();
  m.display_name = s.getColumn(1).getString();
  m.parameters_json = s.getColumn(2).getString();
  m.sample_profile = internal::ReadBlob(s, 3);
  m.produced_by = s.getColumn(4).getString();
  m.create_time_us = s.getColumn(5).getInt64();
  return m;
}

}  // namespace

std::string EdgeModelRepository::ResourceName(std::string_view id) {
  return fmt::format("edgeModels/{}", id);
}

EdgeModel EdgeModelRepository::Create(const EdgeModel& edge_model) {
  ValidateResourceId("id", edge_model.id);
  internal::RequireNonEmpty("produced_by", edge_model.produced_by);
  const std::string name = ResourceName(edge_model.id);
  EdgeModel stored = edge_model;
  stored.create_time_us = internal::TimeOrNow(edge_model.create_time_us);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("creating {}", name), [&] {
    internal::RequireValidJson(connection, "parameters_json", stored.parameters_json);
    Transaction transaction(db_);
    if (internal::Exists(connection, "SELECT 1 FROM edge_models WHERE id = ?", stored.id)) {
      throw AlreadyExistsError(name);
    }
    {
      StatementUse s = connection.Use(
          "INSERT INTO edge_models (id, display_name, parameters_json, sample_profile, "
          "produced_by, create_time_us) VALUES (?, ?, ?, ?, ?, ?)");
      s->bindNoCopy(1, stored.id);
      s->bindNoCopy(2, stored.display_name);
      s->bindNoCopy(3, stored.parameters_json);
      internal::BindBlob(*s, 4, stored.sample_profile);
      s->bindNoCopy(5, stored.produced_by);
      s->bind(6, stored.create_time_us);
      s->exec();
    }
    transaction.Commit();
    return stored;
  });
}

EdgeModel EdgeModelRepository::Get(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("getting {}", name), [&] {
    StatementUse s =
        connection.Use(fmt::format("SELECT {} FROM edge_models WHERE id = ?", kColumns));
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    return ReadEdgeModel(*s);
  });
}

Page<EdgeModel> EdgeModelRepository::List(const PageRequest& request) {
  auto& connection = ConnectionOf(db_);
  return Translated("listing edge models", [&] {
    return internal::RunListQuery<EdgeModel>(
        connection,
        fmt::format("SELECT {} FROM edge_models WHERE (create_time_us, id) > (?, ?) "
                    "ORDER BY create_time_us, id LIMIT ?",
                    kColumns),
        "edgeModels", request, {}, ReadEdgeModel,
        [](const EdgeModel& m) { return std::pair(m.create_time_us, m.id); });
  });
}

void EdgeModelRepository::Delete(const std::string& id) {
  ValidateResourceId("id", id);
  internal::DeleteUnreferenced(db_, "edge_models", id, ResourceName(id),
                               "SELECT id FROM paths WHERE edge_model_id = ? LIMIT 1", "paths");
}

}  // namespace cellsrv::storage
