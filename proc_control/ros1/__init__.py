"""ROS 1 transport in pure Python: join a real ROS 1 graph (rosmaster, rospy, rostopic, rosbag) without ROS.

Standard-library XML-RPC and sockets for the master/slave APIs and TCPROS; rosbags (via proc_control.messages) for
serialisation, md5sums and full message definitions.

Bridge the control process's bus to ROS 1 (outputs go out, inputs come in)::

    from proc_control.messages import Bus, WallClock, default_types
    from proc_control.ros1 import Ros1Bridge, control_topics

    bus = Bus(default_types(), WallClock())
    publish, subscribe = control_topics()           # TopicMap.default() split by direction
    bridge = Ros1Bridge(bus, 'proc_control', publish, subscribe, argv=sys.argv[1:])  # __name:=, a:=b honoured
    bridge.start()                                   # logs and retries while the master is down
    overrides = bridge.parameters()                  # {'/proc_control/physics/mass': 35.42, ...} or {}
    logging.getLogger('proc_control').addHandler(bridge.rosout_handler())
    try:
        ...                                          # run the node on the bus
    finally:
        bridge.close()                               # unregisters from the master

A node on its own::

    with Ros1Node('listener') as node:
        node.subscribe('/chatter', 'std_msgs/String', lambda msg: print(msg.data))
        pub = node.advertise('/out', 'std_msgs/String', latched=True)
        pub.publish(node.types.new('std_msgs/String', data='hello'))
"""

from proc_control.ros1.bridge import Ros1Bridge, control_topics, input_budget, split_directions
from proc_control.ros1.duty import ReadBudget, ReadGuard
from proc_control.ros1.errors import (
    GraphNameError,
    HeaderError,
    LocalAddressError,
    MasterError,
    MasterUnreachableError,
    Ros1Error,
)
from proc_control.ros1.master import MasterClient
from proc_control.ros1.names import NodeIdentity, RosArgs, node_identity, parse_ros_args, resolve_name
from proc_control.ros1.node import Publisher, Ros1Node
from proc_control.ros1.params import SharedParameters, flatten, nest, read_parameters
from proc_control.ros1.rosout import RosoutHandler
from proc_control.ros1.tcpros import Publication, Subscription

__all__ = [
    'GraphNameError',
    'HeaderError',
    'LocalAddressError',
    'MasterClient',
    'MasterError',
    'MasterUnreachableError',
    'NodeIdentity',
    'Publication',
    'Publisher',
    'ReadBudget',
    'ReadGuard',
    'Ros1Bridge',
    'Ros1Error',
    'Ros1Node',
    'RosArgs',
    'RosoutHandler',
    'SharedParameters',
    'Subscription',
    'control_topics',
    'flatten',
    'input_budget',
    'nest',
    'node_identity',
    'parse_ros_args',
    'read_parameters',
    'resolve_name',
    'split_directions',
]
