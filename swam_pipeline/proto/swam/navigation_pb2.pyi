import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class NavigationOutcome(_message.Message):
    __slots__ = ("timestamp", "method", "episode", "split", "band", "scene_seed", "success", "collided", "steps", "spl", "final_distance_m", "driven_m", "route_length_m", "planning_s_per_step")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    EPISODE_FIELD_NUMBER: _ClassVar[int]
    SPLIT_FIELD_NUMBER: _ClassVar[int]
    BAND_FIELD_NUMBER: _ClassVar[int]
    SCENE_SEED_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    COLLIDED_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    SPL_FIELD_NUMBER: _ClassVar[int]
    FINAL_DISTANCE_M_FIELD_NUMBER: _ClassVar[int]
    DRIVEN_M_FIELD_NUMBER: _ClassVar[int]
    ROUTE_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    PLANNING_S_PER_STEP_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    method: str
    episode: str
    split: str
    band: int
    scene_seed: int
    success: bool
    collided: bool
    steps: int
    spl: float
    final_distance_m: float
    driven_m: float
    route_length_m: float
    planning_s_per_step: float
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., method: _Optional[str] = ..., episode: _Optional[str] = ..., split: _Optional[str] = ..., band: _Optional[int] = ..., scene_seed: _Optional[int] = ..., success: _Optional[bool] = ..., collided: _Optional[bool] = ..., steps: _Optional[int] = ..., spl: _Optional[float] = ..., final_distance_m: _Optional[float] = ..., driven_m: _Optional[float] = ..., route_length_m: _Optional[float] = ..., planning_s_per_step: _Optional[float] = ...) -> None: ...
