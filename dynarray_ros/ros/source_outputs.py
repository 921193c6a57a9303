# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What the fusion node publishes after each extraction: the best source and the table of all sources.

``source`` (geometry_msgs/PointStamped) and ``source_pose`` (geometry_msgs/PoseWithCovarianceStamped,
`ros.codecs.sources`) carry the best cluster when its ``L_c`` reaches ``min_log_likelihood``; ``sources``
(MarkerArray, for rviz) and ``source_table`` (PointCloud2, `ros.codecs.source_table`) the first
``max_sources`` clusters, each with its persistent id (`acoustics.source_identity`, associated at every
extraction); ``evidence_grid`` (latched PointCloud2) the evidence copy when one is due. The first four
are published per extraction (``extraction.period``: `acoustics.extraction_schedule`), the evidence
after the packet that made its copy. All are stamped with the stamp of the newest packet used, in the
world frame.
"""

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from dynarray_ros.acoustics.source_identity import SourceIdentities
from dynarray_ros.ros.codecs.evidence_grid import evidence_cloud, evidence_points
from dynarray_ros.ros.codecs.source_table import source_table
from dynarray_ros.ros.codecs.sources import point_stamped, source_pose, sources_marker_array


class SourceOutputs:
    """
    The fusion node's result publishers and the source ids (module docstring).

    Parameters
    ----------
    node : rclpy.node.Node
        Creates the publishers; its ``param(name)`` gives ``min_log_likelihood``, ``max_sources``,
        ``evidence_threshold`` and ``evidence_intensity``.
    grid : core.spatial_grid.GridSpec
        The evidence grid (for the evidence cloud's cell centres).
    extraction : acoustics.source_extraction.ExtractionSettings
        Its ``identity_gate`` and ``identity_keep`` configure the ids.

    """

    def __init__(self, node, grid, extraction):
        self.node = node
        self.grid = grid
        self.identities = SourceIdentities(extraction.identity_gate, extraction.identity_keep)
        self.pub_source = node.create_publisher(PointStamped, 'source', 10)
        self.pub_pose = node.create_publisher(PoseWithCovarianceStamped, 'source_pose', 10)
        self.pub_sources = node.create_publisher(MarkerArray, 'sources', 10)
        self.pub_table = node.create_publisher(PointCloud2, 'source_table', 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.pub_evidence = node.create_publisher(PointCloud2, 'evidence_grid', latched)

    def publish(self, out, world_frame: str, header_stamp):
        """Publish one ``acoustics.packet_fusion.FusionOutput``; return the best cluster published or None."""
        param = self.node.param
        if out.evidence is not None:
            points, values = evidence_points(out.evidence, self.grid, float(param('evidence_threshold')),
                                             param('evidence_intensity'))
            self.pub_evidence.publish(evidence_cloud(points, values, world_frame, header_stamp))
        if not out.extracted:
            return None
        best = out.source(float(param('min_log_likelihood')))
        if best is not None:
            self.pub_source.publish(point_stamped(best.centroid, world_frame, header_stamp))
            if best.covariance is not None:
                self.pub_pose.publish(source_pose(best.centroid, best.covariance, world_frame, header_stamp))
        shown = out.clusters[:int(param('max_sources'))]
        ids = self.identities.assign([c.centroid for c in shown], [c.covariance for c in shown])
        self.pub_sources.publish(sources_marker_array(shown, world_frame, header_stamp))
        self.pub_table.publish(source_table(shown, ids, world_frame, header_stamp))
        return best
