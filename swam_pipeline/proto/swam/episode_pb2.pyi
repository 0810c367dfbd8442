import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Episode(_message.Message):
    __slots__ = ("timestamp", "dataset", "name", "split", "num_frames", "rate_hz", "metric_waypoint_spacing", "start", "end", "image_width", "image_height", "has_depth", "skipped_frames", "index")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    DATASET_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    SPLIT_FIELD_NUMBER: _ClassVar[int]
    NUM_FRAMES_FIELD_NUMBER: _ClassVar[int]
    RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    METRIC_WAYPOINT_SPACING_FIELD_NUMBER: _ClassVar[int]
    START_FIELD_NUMBER: _ClassVar[int]
    END_FIELD_NUMBER: _ClassVar[int]
    IMAGE_WIDTH_FIELD_NUMBER: _ClassVar[int]
    IMAGE_HEIGHT_FIELD_NUMBER: _ClassVar[int]
    HAS_DEPTH_FIELD_NUMBER: _ClassVar[int]
    SKIPPED_FRAMES_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    dataset: str
    name: str
    split: str
    num_frames: int
    rate_hz: float
    metric_waypoint_spacing: float
    start: _timestamp_pb2.Timestamp
    end: _timestamp_pb2.Timestamp
    image_width: int
    image_height: int
    has_depth: bool
    skipped_frames: _containers.RepeatedScalarFieldContainer[int]
    index: int
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., dataset: _Optional[str] = ..., name: _Optional[str] = ..., split: _Optional[str] = ..., num_frames: _Optional[int] = ..., rate_hz: _Optional[float] = ..., metric_waypoint_spacing: _Optional[float] = ..., start: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., end: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., image_width: _Optional[int] = ..., image_height: _Optional[int] = ..., has_depth: _Optional[bool] = ..., skipped_frames: _Optional[_Iterable[int]] = ..., index: _Optional[int] = ...) -> None: ...

class Segment(_message.Message):
    __slots__ = ("timestamp", "id", "kind", "episode", "start_index", "goal_index", "split")
    class Kind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        KIND_UNSPECIFIED: _ClassVar[Segment.Kind]
        TRAIN: _ClassVar[Segment.Kind]
        QUERY: _ClassVar[Segment.Kind]
    KIND_UNSPECIFIED: Segment.Kind
    TRAIN: Segment.Kind
    QUERY: Segment.Kind
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    EPISODE_FIELD_NUMBER: _ClassVar[int]
    START_INDEX_FIELD_NUMBER: _ClassVar[int]
    GOAL_INDEX_FIELD_NUMBER: _ClassVar[int]
    SPLIT_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    id: str
    kind: Segment.Kind
    episode: str
    start_index: int
    goal_index: int
    split: str
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., id: _Optional[str] = ..., kind: _Optional[_Union[Segment.Kind, str]] = ..., episode: _Optional[str] = ..., start_index: _Optional[int] = ..., goal_index: _Optional[int] = ..., split: _Optional[str] = ...) -> None: ...
