#include "cellsrv/api/teaching_service.h"

#include <cmath>

#include <fmt/format.h>

#include "cellsrv/api/convert_teaching.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/teaching/edge_model_store.h"

namespace cellsrv::api {

void TeachingServiceImpl::RegisterResults(OperationResults& results) {
  results.Register<CoarseTeachResult, cell::v1::TeachCoarsePathResult>(
      [](const CoarseTeachResult& r) { return ToProto(r); });
  results.Register<FineTeachResult, cell::v1::TeachFinePathResult>(
      [](const FineTeachResult& r) { return ToProto(r); });
  results.Register<AlignSensorResult, cell::v1::AlignSensorResult>(
      [](const AlignSensorResult& r) { return ToProto(r); });
}

grpc::Status TeachingServiceImpl::CreateEdgeModel(grpc::ServerContext*,
                                                  const cell::v1::CreateEdgeModelRequest* request,
                                                  cell::v1::CreateEdgeModelResponse* response) {
  return Handle("TeachingService.CreateEdgeModel", ctx_.gate, [&] {
    CreateEdgeModelRequest r;
    r.edge_model_id = request->edge_model_id();
    r.display_name = request->display_name();
    r.type = EdgeTypeFromProto(request->type(), "type");
    r.region_y_min_mm = request->region_y_min_mm();
    r.region_y_max_mm = request->region_y_max_mm();
    if (request->has_profile()) r.profile = ProfileFromProto(request->profile(), "profile");
    *response->mutable_edge_model() = ToProto(ctx_.cell.CreateEdgeModel(r), true);
  });
}

grpc::Status TeachingServiceImpl::GetEdgeModel(grpc::ServerContext*,
                                               const cell::v1::GetEdgeModelRequest* request,
                                               cell::v1::GetEdgeModelResponse* response) {
  return Handle("TeachingService.GetEdgeModel", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "edgeModels", "name");
    *response->mutable_edge_model() = ToProto(ctx_.cell.GetEdgeModel(id), true);
  });
}

grpc::Status TeachingServiceImpl::ListEdgeModels(grpc::ServerContext*,
                                                 const cell::v1::ListEdgeModelsRequest* request,
                                                 cell::v1::ListEdgeModelsResponse* response) {
  return Handle("TeachingService.ListEdgeModels", ctx_.gate, [&] {
    const storage::PageRequest page = PageOf(request->page_size(), request->page_token());
    const auto result = ctx_.cell.WithDatabase(
        [&](storage::Database& db) { return storage::EdgeModelRepository(db).List(page); });
    for (const storage::EdgeModel& m : result.items) {
      const teaching::EdgeModelParseResult parsed = teaching::EdgeModelFromJson(m.parameters_json);
      if (!parsed.ok()) {
        throw Error(ErrorCode::kInternal, "EDGE_MODEL_CORRUPT",
                    fmt::format("edgeModels/{} is stored but cannot be read: {}", m.id,
                                parsed.failure_message));
      }
      *response->add_edge_models() = ToProto(EdgeModelRecord{m, parsed.model, {}}, false);
    }
    response->set_next_page_token(result.next_page_token);
  });
}

grpc::Status TeachingServiceImpl::DeleteEdgeModel(grpc::ServerContext*,
                                                  const cell::v1::DeleteEdgeModelRequest* request,
                                                  cell::v1::DeleteEdgeModelResponse*) {
  return Handle("TeachingService.DeleteEdgeModel", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "edgeModels", "name");
    ctx_.cell.WithDatabase(
        [&](storage::Database& db) { storage::EdgeModelRepository(db).Delete(id); });
  });
}

grpc::Status TeachingServiceImpl::LocateEdge(grpc::ServerContext*,
                                             const cell::v1::LocateEdgeRequest* request,
                                             cell::v1::LocateEdgeResponse* response) {
  return Handle("TeachingService.LocateEdge", ctx_.gate, [&] {
    LocateEdgeRequest r;
    if (request->edge_model().empty()) {
      throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                  "edge_model is required: \"edgeModels/{edge_model}\"", "edge_model");
    }
    r.edge_model_id = ParseResourceName(request->edge_model(), "edgeModels", "edge_model");
    if (request->has_profile()) r.profile = ProfileFromProto(request->profile(), "profile");
    if (request->search_y_min_mm() != 0.0 || request->search_y_max_mm() != 0.0) {
      r.search_y_min_mm = request->search_y_min_mm();
      r.search_y_max_mm = request->search_y_max_mm();
    }
    *response = ToProto(ctx_.cell.LocateEdge(r));
  });
}

namespace {

std::string SessionId(const std::string& name) {
  return ParseResourceName(name, "teachingSessions", "name");
}

}  // namespace

grpc::Status TeachingServiceImpl::CreateTeachingSession(
    grpc::ServerContext*, const cell::v1::CreateTeachingSessionRequest* request,
    cell::v1::CreateTeachingSessionResponse* response) {
  return Handle("TeachingService.CreateTeachingSession", ctx_.gate, [&] {
    if (request->edge_model().empty()) {
      throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                  "edge_model is required: \"edgeModels/{edge_model}\"", "edge_model");
    }
    const std::string model = ParseResourceName(request->edge_model(), "edgeModels", "edge_model");
    *response->mutable_teaching_session() =
        ToProto(ctx_.cell.CreateTeachingSession(request->teaching_session_id(), model));
  });
}

grpc::Status TeachingServiceImpl::GetTeachingSession(
    grpc::ServerContext*, const cell::v1::GetTeachingSessionRequest* request,
    cell::v1::GetTeachingSessionResponse* response) {
  return Handle("TeachingService.GetTeachingSession", ctx_.gate, [&] {
    *response->mutable_teaching_session() =
        ToProto(ctx_.cell.GetTeachingSession(SessionId(request->name())));
  });
}

grpc::Status TeachingServiceImpl::DeleteTeachingSession(
    grpc::ServerContext*, const cell::v1::DeleteTeachingSessionRequest* request,
    cell::v1::DeleteTeachingSessionResponse*) {
  return Handle("TeachingService.DeleteTeachingSession", ctx_.gate,
                [&] { ctx_.cell.DeleteTeachingSession(SessionId(request->name())); });
}

grpc::Status TeachingServiceImpl::LocateInSession(grpc::ServerContext* context,
                                                  const cell::v1::LocateInSessionRequest* request,
                                                  cell::v1::LocateInSessionResponse* response) {
  return Handle("TeachingService.LocateInSession", ctx_.gate, [&] {
    *response->mutable_look() =
        ToProto(ctx_.cell.LocateInSession(SessionId(request->name()), CommandFrom(*context)));
  });
}

grpc::Status TeachingServiceImpl::ChooseCandidate(grpc::ServerContext*,
                                                  const cell::v1::ChooseCandidateRequest* request,
                                                  cell::v1::ChooseCandidateResponse* response) {
  return Handle("TeachingService.ChooseCandidate", ctx_.gate, [&] {
    *response->mutable_look() =
        ToProto(ctx_.cell.ChooseCandidate(SessionId(request->name()), request->candidate_index()));
  });
}

grpc::Status TeachingServiceImpl::AlignSensor(grpc::ServerContext* context,
                                              const cell::v1::AlignSensorRequest* request,
                                              cell::v1::AlignSensorResponse* response) {
  return Handle("TeachingService.AlignSensor", ctx_.gate, [&] {
    AlignSensorRequest r;
    r.session_id = SessionId(request->name());
    if (!std::isfinite(request->pass_half_length_mm())) {
      throw Error(ErrorCode::kInvalidArgument, "NOT_FINITE", "pass_half_length_mm must be finite",
                  "pass_half_length_mm");
    }
    if (request->pass_half_length_mm() != 0.0) {
      r.pass_half_length_mm = request->pass_half_length_mm();
    }
    r.keep_position = request->keep_position();
    *response->mutable_operation() =
        ctx_.results.ToProto(ctx_.cell.StartAlignSensor(r, CommandFrom(*context)));
  });
}

grpc::Status TeachingServiceImpl::RecordPoint(grpc::ServerContext*,
                                              const cell::v1::RecordPointRequest* request,
                                              cell::v1::RecordPointResponse* response) {
  return Handle("TeachingService.RecordPoint", ctx_.gate, [&] {
    const auto [point, count] =
        ctx_.cell.RecordPoint(FromProto(*request, SessionId(request->name())));
    *response->mutable_point() = ToProto(point);
    response->set_point_count(count);
  });
}

grpc::Status TeachingServiceImpl::FinishTeachingSession(
    grpc::ServerContext*, const cell::v1::FinishTeachingSessionRequest* request,
    cell::v1::FinishTeachingSessionResponse* response) {
  return Handle("TeachingService.FinishTeachingSession", ctx_.gate, [&] {
    const FinishedSession finished = ctx_.cell.FinishTeachingSession(
        SessionId(request->name()), request->path_id(), request->display_name());
    *response->mutable_path() = ToProto(finished.path, &finished.poses);
  });
}

grpc::Status TeachingServiceImpl::TeachCoarsePath(grpc::ServerContext* context,
                                                  const cell::v1::TeachCoarsePathRequest* request,
                                                  cell::v1::TeachCoarsePathResponse* response) {
  return Handle("TeachingService.TeachCoarsePath", ctx_.gate, [&] {
    *response->mutable_operation() = ctx_.results.ToProto(
        ctx_.cell.StartTeachCoarsePath(FromProto(*request), CommandFrom(*context)));
  });
}

grpc::Status TeachingServiceImpl::TeachFinePath(grpc::ServerContext* context,
                                                const cell::v1::TeachFinePathRequest* request,
                                                cell::v1::TeachFinePathResponse* response) {
  return Handle("TeachingService.TeachFinePath", ctx_.gate, [&] {
    *response->mutable_operation() = ctx_.results.ToProto(
        ctx_.cell.StartTeachFinePath(FromProto(*request), CommandFrom(*context)));
  });
}

grpc::Status TeachingServiceImpl::GetPath(grpc::ServerContext*,
                                          const cell::v1::GetPathRequest* request,
                                          cell::v1::GetPathResponse* response) {
  return Handle("TeachingService.GetPath", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "paths", "name");
    ctx_.cell.WithDatabase([&](storage::Database& db) {
      storage::PathRepository paths(db);
      const storage::Path path = paths.Get(id);
      const std::vector<Pose> poses = paths.LoadPoses(id);
      *response->mutable_path() = ToProto(path, &poses);
    });
  });
}

grpc::Status TeachingServiceImpl::ListPaths(grpc::ServerContext*,
                                            const cell::v1::ListPathsRequest* request,
                                            cell::v1::ListPathsResponse* response) {
  return Handle("TeachingService.ListPaths", ctx_.gate, [&] {
    const storage::PageRequest page = PageOf(request->page_size(), request->page_token());
    std::optional<storage::PathKind> kind;
    switch (request->kind()) {
      case cell::v1::PATH_KIND_UNSPECIFIED:
        break;
      case cell::v1::PATH_KIND_COARSE:
        kind = storage::PathKind::kCoarse;
        break;
      case cell::v1::PATH_KIND_FINE:
        kind = storage::PathKind::kFine;
        break;
      default:
        throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM_VALUE",
                    fmt::format("kind = {} is not a PathKind", static_cast<int>(request->kind())),
                    "kind");
    }
    const auto result = ctx_.cell.WithDatabase(
        [&](storage::Database& db) { return storage::PathRepository(db).List(page, kind); });
    for (const storage::Path& p : result.items) *response->add_paths() = ToProto(p, nullptr);
    response->set_next_page_token(result.next_page_token);
  });
}

grpc::Status TeachingServiceImpl::DeletePath(grpc::ServerContext*,
                                             const cell::v1::DeletePathRequest* request,
                                             cell::v1::DeletePathResponse*) {
  return Handle("TeachingService.DeletePath", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "paths", "name");
    ctx_.cell.WithDatabase([&](storage::Database& db) { storage::PathRepository(db).Delete(id); });
  });
}

}  // namespace cellsrv::api
