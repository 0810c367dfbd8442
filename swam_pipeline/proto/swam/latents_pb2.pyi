import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from swam_pipeline.proto.swam import action_pb2 as _action_pb2
from swam_pipeline.proto.swam import episode_pb2 as _episode_pb2
from swam_pipeline.proto.swam import tensor_pb2 as _tensor_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class LatentFrame(_message.Message):
    __slots__ = ("timestamp", "episode", "index", "rgb", "depth")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    EPISODE_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    RGB_FIELD_NUMBER: _ClassVar[int]
    DEPTH_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    episode: str
    index: int
    rgb: _tensor_pb2.Tensor
    depth: _tensor_pb2.Tensor
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., episode: _Optional[str] = ..., index: _Optional[int] = ..., rgb: _Optional[_Union[_tensor_pb2.Tensor, _Mapping]] = ..., depth: _Optional[_Union[_tensor_pb2.Tensor, _Mapping]] = ...) -> None: ...

class LatentSegment(_message.Message):
    __slots__ = ("timestamp", "segment", "actions", "goal_position", "rgb_clip", "depth_clip", "frame_stamps", "rescaled_goals")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    SEGMENT_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_FIELD_NUMBER: _ClassVar[int]
    GOAL_POSITION_FIELD_NUMBER: _ClassVar[int]
    RGB_CLIP_FIELD_NUMBER: _ClassVar[int]
    DEPTH_CLIP_FIELD_NUMBER: _ClassVar[int]
    FRAME_STAMPS_FIELD_NUMBER: _ClassVar[int]
    RESCALED_GOALS_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    segment: _episode_pb2.Segment
    actions: _action_pb2.ActionSequence
    goal_position: _action_pb2.Vector2
    rgb_clip: _tensor_pb2.Tensor
    depth_clip: _tensor_pb2.Tensor
    frame_stamps: _containers.RepeatedCompositeFieldContainer[_timestamp_pb2.Timestamp]
    rescaled_goals: _containers.RepeatedCompositeFieldContainer[RescaledGoal]
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., segment: _Optional[_Union[_episode_pb2.Segment, _Mapping]] = ..., actions: _Optional[_Union[_action_pb2.ActionSequence, _Mapping]] = ..., goal_position: _Optional[_Union[_action_pb2.Vector2, _Mapping]] = ..., rgb_clip: _Optional[_Union[_tensor_pb2.Tensor, _Mapping]] = ..., depth_clip: _Optional[_Union[_tensor_pb2.Tensor, _Mapping]] = ..., frame_stamps: _Optional[_Iterable[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]]] = ..., rescaled_goals: _Optional[_Iterable[_Union[RescaledGoal, _Mapping]]] = ...) -> None: ...

class RescaledGoal(_message.Message):
    __slots__ = ("steps", "goal_stamp", "actions")
    STEPS_FIELD_NUMBER: _ClassVar[int]
    GOAL_STAMP_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_FIELD_NUMBER: _ClassVar[int]
    steps: int
    goal_stamp: _timestamp_pb2.Timestamp
    actions: _action_pb2.ActionSequence
    def __init__(self, steps: _Optional[int] = ..., goal_stamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., actions: _Optional[_Union[_action_pb2.ActionSequence, _Mapping]] = ...) -> None: ...
