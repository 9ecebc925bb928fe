#include "cellsrv/api/localisation_service.h"

#include <fmt/format.h>

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/convert_localisation.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/path_repository.h"

namespace cellsrv::api {

void LocalisationServiceImpl::RegisterResults(OperationResults& results) {
  results.Register<ReferencePartResult, cell::v1::CreateReferencePartResult>(
      [](const ReferencePartResult& r) { return ToProto(r); });
  results.Register<LocaliseResult, cell::v1::LocalisePartResult>(
      [](const LocaliseResult& r) { return ToProto(r); });
  results.Register<TableBackgroundResult, cell::v1::CaptureTableBackgroundResult>(
      [](const TableBackgroundResult& r) { return ToProto(r); });
}

grpc::Status LocalisationServiceImpl::CreateReferencePart(
    grpc::ServerContext* context, const cell::v1::CreateReferencePartRequest* request,
    cell::v1::CreateReferencePartResponse* response) {
  return Handle("LocalisationService.CreateReferencePart", ctx_.gate, [&] {
    *response->mutable_operation() = ctx_.results.ToProto(
        ctx_.cell.StartCreateReferencePart(FromProto(*request), CommandFrom(*context)));
  });
}

grpc::Status LocalisationServiceImpl::GetReferencePart(
    grpc::ServerContext*, const cell::v1::GetReferencePartRequest* request,
    cell::v1::GetReferencePartResponse* response) {
  return Handle("LocalisationService.GetReferencePart", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "referenceParts", "name");
    const ReferencePartRecord record = ctx_.cell.GetReferencePart(id);
    *response->mutable_reference_part() = ToProto(record, request->include_scans());
  });
}

grpc::Status LocalisationServiceImpl::ListReferenceParts(
    grpc::ServerContext*, const cell::v1::ListReferencePartsRequest* request,
    cell::v1::ListReferencePartsResponse* response) {
  return Handle("LocalisationService.ListReferenceParts", ctx_.gate, [&] {
    const storage::PageRequest page = PageOf(request->page_size(), request->page_token());
    const auto result = ctx_.cell.WithDatabase(
        [&](storage::Database& db) { return storage::ReferencePartRepository(db).List(page); });
    for (const storage::ReferencePart& p : result.items) {
      *response->add_reference_parts() = ToProto(Cell::ParseReferencePart(p), false);
    }
    response->set_next_page_token(result.next_page_token);
  });
}

grpc::Status LocalisationServiceImpl::DeleteReferencePart(
    grpc::ServerContext*, const cell::v1::DeleteReferencePartRequest* request,
    cell::v1::DeleteReferencePartResponse*) {
  return Handle("LocalisationService.DeleteReferencePart", ctx_.gate, [&] {
    ctx_.cell.DeleteReferencePart(ParseResourceName(request->name(), "referenceParts", "name"));
  });
}

grpc::Status LocalisationServiceImpl::LocalisePart(grpc::ServerContext* context,
                                                   const cell::v1::LocalisePartRequest* request,
                                                   cell::v1::LocalisePartResponse* response) {
  return Handle("LocalisationService.LocalisePart", ctx_.gate, [&] {
    *response->mutable_operation() = ctx_.results.ToProto(
        ctx_.cell.StartLocalisePart(FromProto(*request), CommandFrom(*context)));
  });
}

grpc::Status LocalisationServiceImpl::GetLocalisation(
    grpc::ServerContext*, const cell::v1::GetLocalisationRequest* request,
    cell::v1::GetLocalisationResponse* response) {
  return Handle("LocalisationService.GetLocalisation", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "localisations", "name");
    *response->mutable_localisation() = ToProto(ctx_.cell.WithDatabase(
        [&](storage::Database& db) { return storage::LocalisationRepository(db).Get(id); }));
  });
}

grpc::Status LocalisationServiceImpl::ListLocalisations(
    grpc::ServerContext*, const cell::v1::ListLocalisationsRequest* request,
    cell::v1::ListLocalisationsResponse* response) {
  return Handle("LocalisationService.ListLocalisations", ctx_.gate, [&] {
    const storage::PageRequest page = PageOf(request->page_size(), request->page_token());
    const std::string reference =
        request->reference_part().empty()
            ? std::string()
            : ParseResourceName(request->reference_part(), "referenceParts", "reference_part");
    const auto result = ctx_.cell.WithDatabase([&](storage::Database& db) {
      return storage::LocalisationRepository(db).List(page, reference);
    });
    for (const storage::Localisation& l : result.items) *response->add_localisations() = ToProto(l);
    response->set_next_page_token(result.next_page_token);
  });
}

grpc::Status LocalisationServiceImpl::DeleteLocalisation(
    grpc::ServerContext*, const cell::v1::DeleteLocalisationRequest* request,
    cell::v1::DeleteLocalisationResponse*) {
  return Handle("LocalisationService.DeleteLocalisation", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "localisations", "name");
    ctx_.cell.WithDatabase(
        [&](storage::Database& db) { storage::LocalisationRepository(db).Delete(id); });
  });
}

grpc::Status LocalisationServiceImpl::TransferPath(grpc::ServerContext*,
                                                   const cell::v1::TransferPathRequest* request,
                                                   cell::v1::TransferPathResponse* response) {
  return Handle("LocalisationService.TransferPath", ctx_.gate, [&] {
    const std::string path_id = ParseResourceName(request->path(), "paths", "path");
    const std::string localisation_id =
        ParseResourceName(request->localisation(), "localisations", "localisation");
    const std::vector<Pose> poses = ctx_.cell.TransferPath(path_id, localisation_id);
    for (const Pose& p : poses) *response->add_feature_poses() = ToProto(p);
  });
}

grpc::Status LocalisationServiceImpl::CaptureTableBackground(
    grpc::ServerContext* context, const cell::v1::CaptureTableBackgroundRequest* request,
    cell::v1::CaptureTableBackgroundResponse* response) {
  return Handle("LocalisationService.CaptureTableBackground", ctx_.gate, [&] {
    *response->mutable_operation() = ctx_.results.ToProto(ctx_.cell.StartCaptureTableBackground(
        request->table_background_id(), CommandFrom(*context)));
  });
}

}  // namespace cellsrv::api
