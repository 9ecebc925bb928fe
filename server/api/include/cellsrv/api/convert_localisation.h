#pragma once

// Localisation's wire forms (cell.v1 localisation_service.proto) to and from the core's.

#include "cell/v1/localisation_service.pb.h"
#include "cellsrv/cell/localisation.h"

namespace cellsrv::api {

/// A key area from the wire (0 fields take their defaults); throws kInvalidArgument naming
/// `field`.
localisation::KeyArea FromProto(const cell::v1::KeyArea& area, const std::string& field);
cell::v1::KeyArea ToProto(const localisation::KeyArea& area);

ReferencePartRequest FromProto(const cell::v1::CreateReferencePartRequest& request);
LocaliseRequest FromProto(const cell::v1::LocalisePartRequest& request);

cell::v1::ReferencePart ToProto(const ReferencePartRecord& record, bool with_scans);
cell::v1::Localisation ToProto(const storage::Localisation& localisation);
cell::v1::CreateReferencePartResult ToProto(const ReferencePartResult& result);
cell::v1::LocalisePartResult ToProto(const LocaliseResult& result);
/// The image size is not stored with the background: it is the image's.
cell::v1::TableBackground ToProto(const storage::TableBackground& background, int width_px,
                                  int height_px);
cell::v1::CaptureTableBackgroundResult ToProto(const TableBackgroundResult& result);

}  // namespace cellsrv::api
