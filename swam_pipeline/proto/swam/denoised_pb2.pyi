import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from swam_pipeline.proto.swam import episode_pb2 as _episode_pb2
from swam_pipeline.proto.swam import plan_pb2 as _plan_pb2
from swam_pipeline.proto.swam import tensor_pb2 as _tensor_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class DenoisedSample(_message.Message):
    __slots__ = ("timestamp", "segment", "sampler", "steps", "seed", "rgb", "depth", "actions", "visual_tokens", "action_tokens", "denoise_seconds", "metric_waypoint_spacing", "frame_stamps", "time_breakdown", "timestep_spacing", "method")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    SEGMENT_FIELD_NUMBER: _ClassVar[int]
    SAMPLER_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    RGB_FIELD_NUMBER: _ClassVar[int]
    DEPTH_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_FIELD_NUMBER: _ClassVar[int]
    VISUAL_TOKENS_FIELD_NUMBER: _ClassVar[int]
    ACTION_TOKENS_FIELD_NUMBER: _ClassVar[int]
    DENOISE_SECONDS_FIELD_NUMBER: _ClassVar[int]
    METRIC_WAYPOINT_SPACING_FIELD_NUMBER: _ClassVar[int]
    FRAME_STAMPS_FIELD_NUMBER: _ClassVar[int]
    TIME_BREAKDOWN_FIELD_NUMBER: _ClassVar[int]
    TIMESTEP_SPACING_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    segment: _episode_pb2.Segment
    sampler: str
    steps: int
    seed: int
    rgb: _tensor_pb2.Tensor
    depth: _tensor_pb2.Tensor
    actions: _tensor_pb2.Tensor
    visual_tokens: _tensor_pb2.Tensor
    action_tokens: _tensor_pb2.Tensor
    denoise_seconds: float
    metric_waypoint_spacing: float
    frame_stamps: _containers.RepeatedCompositeFieldContainer[_timestamp_pb2.Timestamp]
    time_breakdown: _containers.RepeatedCompositeFieldContainer[_plan_pb2.TimePart]
    timestep_spacing: str
    method: str
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., segment: _Optional[_Union[_episode_pb2.Segment, _Mapping]] = ..., sampler: _Optional[str] = ..., steps: _Optional[int] = ..., seed: _Optional[int] = ..., rgb: _Optional[_Union[_tensor_pb2.Tensor, _Mapping]] = ..., depth: _Optional[_Union[_tensor_pb2.Tensor, _Mapping]] = ..., actions: _Optional[_Union[_tensor_pb2.Tensor, _Mapping]] = ..., visual_tokens: _Optional[_Union[_tensor_pb2.Tensor, _Mapping]] = ..., action_tokens: _Optional[_Union[_tensor_pb2.Tensor, _Mapping]] = ..., denoise_seconds: _Optional[float] = ..., metric_waypoint_spacing: _Optional[float] = ..., frame_stamps: _Optional[_Iterable[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]]] = ..., time_breakdown: _Optional[_Iterable[_Union[_plan_pb2.TimePart, _Mapping]]] = ..., timestep_spacing: _Optional[str] = ..., method: _Optional[str] = ...) -> None: ...
