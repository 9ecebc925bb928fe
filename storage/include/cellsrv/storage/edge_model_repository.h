#pragma once

// Edge models: what the teaching code learned from a sample laser profile.

#include <cstdint>
#include <string>
#include <string_view>

#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::storage {

struct EdgeModel {
  std::string id;  ///< Resource id, [a-z][a-z0-9-]{0,62}.
  std::string display_name;
  /// The learned parameters as a JSON document (readable in SQL with json_extract). Must be
  /// valid JSON.
  std::string parameters_json;
  /// The sample laser profile it was learned from, as the teaching code serialises it.
  Blob sample_profile;
  /// What made it, normally the operation name. Required.
  std::string produced_by;
  /// [us since the Unix epoch, UTC] 0 on Create means "now".
  std::int64_t create_time_us = 0;
};

/// Edge models stored in a Database. Same threading as the Database, which must outlive it.
class EdgeModelRepository {
 public:
  explicit EdgeModelRepository(Database& db) : db_(db) {}

  /// "edgeModels/{id}".
  static std::string ResourceName(std::string_view id);

  /// Stores a new edge model and returns it as stored.
  /// @throws InvalidArgumentError for a bad id, invalid JSON or an empty produced_by.
  /// @throws AlreadyExistsError if the id is taken.
  EdgeModel Create(const EdgeModel& edge_model);

  /// @throws NotFoundError if there is no such edge model.
  EdgeModel Get(const std::string& id);

  /// Edge models ordered by (create_time_us, id).
  /// @throws InvalidArgumentError for a negative page_size or a bad page_token.
  Page<EdgeModel> List(const PageRequest& request);

  /// @throws NotFoundError if there is no such edge model.
  /// @throws FailedPreconditionError if a path was taught with it.
  void Delete(const std::string& id);

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
