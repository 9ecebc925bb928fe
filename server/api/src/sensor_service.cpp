#include "cellsrv/api/sensor_service.h"

#include <cmath>
#include <thread>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/convert_robot.h"
#include "cellsrv/api/convert_sensor.h"

namespace cellsrv::api {

namespace {

// How often a blocked stream wakes to notice that its client went away or the server stops.
constexpr auto kPollClient = std::chrono::milliseconds(50);

}  // namespace

void SensorServiceImpl::RegisterResults(OperationResults& results) {
  results.Register<ScanResult, cell::v1::ScanResult>([](const ScanResult& scan) {
    cell::v1::ScanResult r;
    r.set_profile_count(scan.profile_count);
    r.set_first_sequence(scan.first_sequence);
    r.set_last_sequence(scan.last_sequence);
    r.set_unpaired_count(scan.unpaired_count);
    r.set_dropped_count(scan.dropped_count);
    *r.mutable_duration() = ToProtoDuration(scan.duration);
    return r;
  });
}

grpc::Status SensorServiceImpl::GetLatestProfile(grpc::ServerContext*,
                                                 const cell::v1::GetLatestProfileRequest*,
                                                 cell::v1::GetLatestProfileResponse* response) {
  return Handle("SensorService.GetLatestProfile", ctx_.gate, [&] {
    const Profile profile = ctx_.cell.LatestProfile();
    if (profile.sequence == 0) {
      throw Error(ErrorCode::kNotFound, "NO_PROFILE",
                  "the scanner has not exposed a profile yet; start it (StartProfileScanner) or "
                  "trigger one (TriggerProfile)");
    }
    *response->mutable_profile() = ToProto(profile);
    response->set_mode(ToProto(ctx_.cell.scanner_mode()));
  });
}

grpc::Status SensorServiceImpl::StreamProfiles(
    grpc::ServerContext* context, const cell::v1::StreamProfilesRequest* request,
    grpc::ServerWriter<cell::v1::StreamProfilesResponse>* writer) {
  return Handle("SensorService.StreamProfiles", ctx_.gate, [&] {
    if (request->decimation() < 0 || request->decimation() > 10000) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_DECIMATION",
                  fmt::format("decimation must be 0 to 10000, got {}", request->decimation()),
                  "decimation");
    }
    const auto decimation = static_cast<std::uint64_t>(std::max(1, request->decimation()));
    const std::int64_t limit = StreamLimit(request->max_messages());
    // An operator view: polls the latest profile (in wall time, as StreamRobotState) and sends
    // each new one that passes the decimation; never consumes the scanner's buffer, so it does
    // not take profiles away from the paired scans.
    std::uint64_t last = ctx_.cell.LatestProfile().sequence;
    std::uint64_t last_sent = last;
    std::int64_t sent = 0;
    while (!context->IsCancelled()) {
      if (ctx_.cell.operations().shutting_down()) ThrowShuttingDown("the profile stream");
      const Profile profile = ctx_.cell.LatestProfile();
      if (profile.sequence == last) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
        continue;
      }
      last = profile.sequence;
      if (profile.sequence % decimation != 0) continue;
      cell::v1::StreamProfilesResponse message;
      *message.mutable_profile() = ToProto(profile);
      const std::uint64_t expected = last_sent / decimation + 1;
      const std::uint64_t got = profile.sequence / decimation;
      message.set_skipped_profiles(last_sent == 0 || got <= expected ? 0 : got - expected);
      last_sent = profile.sequence;
      if (!writer->Write(message)) return;  // the client went away
      if (++sent == limit) return;
    }
  });
}

grpc::Status SensorServiceImpl::StartProfileScanner(
    grpc::ServerContext* context, const cell::v1::StartProfileScannerRequest* request,
    cell::v1::StartProfileScannerResponse* response) {
  return Handle("SensorService.StartProfileScanner", ctx_.gate, [&] {
    response->set_mode(
        ToProto(ctx_.cell.StartProfileScanner(request->rate_hz(), CommandFrom(*context))));
  });
}

grpc::Status SensorServiceImpl::StopProfileScanner(grpc::ServerContext* context,
                                                   const cell::v1::StopProfileScannerRequest*,
                                                   cell::v1::StopProfileScannerResponse* response) {
  return Handle("SensorService.StopProfileScanner", ctx_.gate, [&] {
    response->set_mode(ToProto(ctx_.cell.StopProfileScanner(CommandFrom(*context))));
  });
}

grpc::Status SensorServiceImpl::TriggerProfile(grpc::ServerContext* context,
                                               const cell::v1::TriggerProfileRequest* request,
                                               cell::v1::TriggerProfileResponse* response) {
  return Handle("SensorService.TriggerProfile", ctx_.gate, [&] {
    const ScanSample sample =
        ctx_.cell.TriggerProfile(request->wait_for_pose(), CommandFrom(*context));
    *response->mutable_profile() = ToProto(sample.profile);
    if (sample.pose) *response->mutable_latched_pose() = ToProto(*sample.pose);
  });
}

grpc::Status SensorServiceImpl::StreamScan(
    grpc::ServerContext* context, const cell::v1::StreamScanRequest* request,
    grpc::ServerWriter<cell::v1::StreamScanResponse>* writer) {
  return Handle("SensorService.StreamScan", ctx_.gate, [&] {
    const std::int64_t limit = StreamLimit(request->max_messages());
    PairedScans::Reader reader = ctx_.cell.paired_scans().OpenReader();
    // The reader is open: a client that waits for the initial metadata knows that every profile
    // from now on will reach it (before it starts a scan, say).
    writer->SendInitialMetadata();
    std::int64_t sent = 0;
    while (!context->IsCancelled()) {
      if (ctx_.cell.operations().shutting_down()) ThrowShuttingDown("the scan stream");
      // Throws kResourceExhausted (SCAN_READER_BEHIND) once this reader fell further behind
      // than the buffer: the stream ends with it, never with a silent gap.
      for (const ScanSample& sample :
           reader.Read(256, std::chrono::steady_clock::now() + kPollClient)) {
        if (!writer->Write(ToProto(sample))) return;  // the client went away
        if (++sent == limit) return;
      }
    }
  });
}

grpc::Status SensorServiceImpl::Scan(grpc::ServerContext* context,
                                     const cell::v1::ScanRequest* request,
                                     cell::v1::ScanResponse* response) {
  return Handle("SensorService.Scan", ctx_.gate, [&] {
    ScanRequest scan;
    scan.T_base_tool =
        FromProto(request->base_tool_pose(), "base_tool_pose", request->has_base_tool_pose());
    if (request->speed_mm_per_s() != 0.0) scan.speed_mm_per_s = request->speed_mm_per_s();
    if (request->rate_hz() != 0.0) scan.rate_hz = request->rate_hz();
    *response->mutable_operation() =
        ctx_.results.ToProto(ctx_.cell.StartScan(scan, CommandFrom(*context)));
  });
}

grpc::Status SensorServiceImpl::GetCameraImage(grpc::ServerContext*,
                                               const cell::v1::GetCameraImageRequest* request,
                                               cell::v1::GetCameraImageResponse* response) {
  return Handle("SensorService.GetCameraImage", ctx_.gate, [&] {
    if (request->camera_id().empty()) ThrowRequired("camera_id");
    const CameraFrame frame = ctx_.cell.GrabImage(request->camera_id());
    std::vector<unsigned char> png;
    if (frame.image.empty() || !cv::imencode(".png", frame.image, png)) {
      throw Error(
          ErrorCode::kInternal, "ENCODING_FAILED",
          fmt::format("camera '{}': the frame could not be encoded as PNG", request->camera_id()));
    }
    response->set_camera_id(request->camera_id());
    response->set_png_data(png.data(), png.size());
    response->set_width_px(frame.image.cols);
    response->set_height_px(frame.image.rows);
    *response->mutable_cell_time() = ToProtoDuration(frame.time);
    response->set_sequence(frame.sequence);
  });
}

}  // namespace cellsrv::api
