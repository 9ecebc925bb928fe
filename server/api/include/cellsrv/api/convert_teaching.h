#pragma once

// to_proto / from_proto of teaching's vocabulary (teaching_service.proto).

#include <string>
#include <vector>
#include "cell/v1/teaching_service.pb.h"

#include "cellsrv/cell/teaching.h"

namespace cellsrv::api {

/// kInvalidArgument naming `field` for UNSPECIFIED or a value the proto does not define.
teaching::EdgeType EdgeTypeFromProto(cell::v1::EdgeType type, const std::string& field);
cell::v1::EdgeType ToProto(teaching::EdgeType type);
/// kInvalidArgument naming `field` when y_mm, z_mm and valid differ in size, intensity is
/// neither empty nor as long, or a valid point is not finite. Invalid points become NaN.
Profile ProfileFromProto(const cell::v1::Profile& profile, const std::string& field);
/// With the sample profile unless `with_profile` is false (List leaves it out).
cell::v1::EdgeModel ToProto(const EdgeModelRecord& record, bool with_profile);
cell::v1::LocateEdgeResponse ToProto(const LocateEdgeResult& result);
/// Every field checked; zeros take the defaults.
CoarseTeachRequest FromProto(const cell::v1::TeachCoarsePathRequest& request);
/// With the poses when given.
cell::v1::Path ToProto(const storage::Path& path, const std::vector<Pose>* poses);
cell::v1::TeachCoarsePathResult ToProto(const CoarseTeachResult& result);
FineTeachRequest FromProto(const cell::v1::TeachFinePathRequest& request);
cell::v1::TeachFinePathResult ToProto(const FineTeachResult& result);
cell::v1::EdgeLocateStatus ToProto(teaching::EdgeStatus status);
cell::v1::EdgeCandidate ToProto(const teaching::EdgeCandidate& candidate);
cell::v1::SessionLook ToProto(const SessionLook& look);
cell::v1::RecordedPoint ToProto(const RecordedPoint& point);
cell::v1::TeachingSession ToProto(const TeachingSession& session);
cell::v1::AlignSensorResult ToProto(const AlignSensorResult& result);
/// kInvalidArgument naming `orientation` for a value the proto does not define.
RecordPointRequest FromProto(const cell::v1::RecordPointRequest& request, std::string session_id);

}  // namespace cellsrv::api
