"""grid_map's ``grid_map_msgs/msg/GridMap`` over DDS: the cyclonedds IDL types of the ROS 2 message.

A ROS 2 node's GridMap topic ``/omnistair/elevation_map`` is the DDS topic ``rt/omnistair/elevation_map``
(:data:`ELEVATION_MAP_TOPIC`) of type ``grid_map_msgs::msg::dds_::GridMap_``; its std_msgs parts are
``std_msgs::msg::dds_::Float32MultiArray_`` and friends. Readers and writers are made with :class:`GridMap_`
(``Node.reader(ELEVATION_MAP_TOPIC, GridMap_)``); samples go in and out as bytes with the numpy codec of
:mod:`omnistair.io.grid_map` (re-exported here: :class:`GridMapMsg`, :func:`encode_grid_map`,
:func:`decode_grid_map`, :func:`grid_map_cells_to_xyz`), whose module docstring gives the index convention.
"""

# no "from __future__ import annotations": cyclonedds reads the IDL annotations at run time

from dataclasses import dataclass, field

import cyclonedds.idl as idl
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types

from omnistair.dds.ros2_msgs import Header_, Pose_, ros_topic
from omnistair.io.grid_map import (GRID_MAP_MSGTYPE, GridMapMsg, decode_grid_map, encode_grid_map,
                                   grid_map_cells_to_xyz)

__all__ = ["ELEVATION_MAP_TOPIC", "MultiArrayDimension_", "MultiArrayLayout_", "Float32MultiArray_", "GridMapInfo_",
           "GridMap_", "GRID_MAP_MSGTYPE", "GridMapMsg", "decode_grid_map", "encode_grid_map", "grid_map_cells_to_xyz"]

ELEVATION_MAP_TOPIC = ros_topic("/omnistair/elevation_map")
"""The DDS topic of omnistair's elevation map (``rt/omnistair/elevation_map``)."""


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MultiArrayDimension_(idl.IdlStruct, typename="std_msgs.msg.dds_.MultiArrayDimension_"):
  label: str = ""
  size: types.uint32 = 0
  stride: types.uint32 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MultiArrayLayout_(idl.IdlStruct, typename="std_msgs.msg.dds_.MultiArrayLayout_"):
  dim: types.sequence[MultiArrayDimension_] = field(default_factory=list)
  data_offset: types.uint32 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Float32MultiArray_(idl.IdlStruct, typename="std_msgs.msg.dds_.Float32MultiArray_"):
  layout: MultiArrayLayout_ = field(default_factory=MultiArrayLayout_)
  data: types.sequence[types.float32] = field(default_factory=list)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class GridMapInfo_(idl.IdlStruct, typename="grid_map_msgs.msg.dds_.GridMapInfo_"):
  resolution: types.float64 = 0.0
  length_x: types.float64 = 0.0
  length_y: types.float64 = 0.0
  pose: Pose_ = field(default_factory=Pose_)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class GridMap_(idl.IdlStruct, typename="grid_map_msgs.msg.dds_.GridMap_"):
  header: Header_ = field(default_factory=Header_)
  info: GridMapInfo_ = field(default_factory=GridMapInfo_)
  layers: types.sequence[str] = field(default_factory=list)
  basic_layers: types.sequence[str] = field(default_factory=list)
  data: types.sequence[Float32MultiArray_] = field(default_factory=list)
  outer_start_index: types.uint16 = 0
  inner_start_index: types.uint16 = 0
