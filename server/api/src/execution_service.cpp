#include "cellsrv/api/execution_service.h"

#include <fmt/format.h>

#include "cellsrv/api/convert_execution.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/run_repository.h"

namespace cellsrv::api {

void ExecutionServiceImpl::RegisterResults(OperationResults& results) {
  results.Register<ExecuteResult, cell::v1::ExecutePathResult>(
      [](const ExecuteResult& r) { return ToProto(r); });
}

grpc::Status ExecutionServiceImpl::ExecutePath(grpc::ServerContext* context,
                                               const cell::v1::ExecutePathRequest* request,
                                               cell::v1::ExecutePathResponse* response) {
  return Handle("ExecutionService.ExecutePath", ctx_.gate, [&] {
    *response->mutable_operation() = ctx_.results.ToProto(
        ctx_.cell.StartExecutePath(FromProto(*request), CommandFrom(*context)));
  });
}

grpc::Status ExecutionServiceImpl::GetRun(grpc::ServerContext*,
                                          const cell::v1::GetRunRequest* request,
                                          cell::v1::GetRunResponse* response) {
  return Handle("ExecutionService.GetRun", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "runs", "name");
    ctx_.cell.WithDatabase([&](storage::Database& db) {
      storage::RunRepository runs(db);
      const storage::Run run = runs.Get(id);
      std::vector<storage::TrackingErrorSample> samples;
      if (request->include_samples()) samples = runs.LoadTrackingError(id);
      *response->mutable_run() = ToProto(run, samples);
    });
  });
}

grpc::Status ExecutionServiceImpl::ListRuns(grpc::ServerContext*,
                                            const cell::v1::ListRunsRequest* request,
                                            cell::v1::ListRunsResponse* response) {
  return Handle("ExecutionService.ListRuns", ctx_.gate, [&] {
    const storage::PageRequest page = PageOf(request->page_size(), request->page_token());
    std::optional<std::string> path;
    if (!request->path().empty()) path = ParseResourceName(request->path(), "paths", "path");
    const auto result = ctx_.cell.WithDatabase(
        [&](storage::Database& db) { return storage::RunRepository(db).List(page, path); });
    for (const storage::Run& run : result.items) *response->add_runs() = ToProto(run, {});
    response->set_next_page_token(result.next_page_token);
  });
}

grpc::Status ExecutionServiceImpl::StreamTrackingError(
    grpc::ServerContext* context, const cell::v1::StreamTrackingErrorRequest* request,
    grpc::ServerWriter<cell::v1::StreamTrackingErrorResponse>* writer) {
  return Handle("ExecutionService.StreamTrackingError", ctx_.gate, [&] {
    const std::string operation =
        request->operation().empty()
            ? std::string()
            : ParseResourceName(request->operation(), "operations", "operation");
    const std::shared_ptr<const TrackingFeed> feed = ctx_.cell.TrackingFeedOf(operation);
    std::size_t sent = 0;
    while (!context->IsCancelled()) {
      if (ctx_.cell.operations().shutting_down()) ThrowShuttingDown("the tracking error stream");
      // Waits in wall time, briefly, so that a cancelled call or a shutdown is seen soon.
      const TrackingFeed::Update update = feed->WaitFrom(sent, std::chrono::milliseconds(100));
      if (!update.samples.empty() || update.done) {
        cell::v1::StreamTrackingErrorResponse message;
        for (const storage::TrackingErrorSample& s : update.samples) {
          *message.add_samples() = ToProto(s);
        }
        message.set_tool_s_mm(update.tool_s_mm);
        message.set_path_length_mm(feed->path_length_mm());
        sent += update.samples.size();
        if (!update.samples.empty() && !writer->Write(message)) return;
      }
      if (update.done) return;
    }
  });
}

}  // namespace cellsrv::api
