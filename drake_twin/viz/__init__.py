"""drake_twin.viz (see docs/architecture.md): Meshcat review of plans — the observed
cloud, the twins, the robot, every candidate coloured by its GP probability, the
chosen plan animated, and a self-contained static HTML page. Optional: nothing in
planning imports it; Meshcat is always passed in."""

from drake_twin.viz.recording import gripper_width_at, record_plan
from drake_twin.viz.review import REVIEW_HTML, load_candidate_views, load_twin_views, review, write_review_html
from drake_twin.viz.scene import (
    CANDIDATES_PATH,
    CLOUD_PATH,
    SCENE_PREFIX,
    CandidateView,
    ReviewScene,
    TwinView,
    VizError,
    build_review_scene,
    label_name,
    probability_color,
    set_robot,
    show_cloud,
)

__all__ = [
    # scene from explicit inputs
    "CANDIDATES_PATH",
    "CLOUD_PATH",
    "SCENE_PREFIX",
    "CandidateView",
    "ReviewScene",
    "TwinView",
    "VizError",
    "build_review_scene",
    "label_name",
    "probability_color",
    "set_robot",
    "show_cloud",
    # plan animation
    "gripper_width_at",
    "record_plan",
    # run folders
    "REVIEW_HTML",
    "load_candidate_views",
    "load_twin_views",
    "review",
    "write_review_html",
]

# plotting glue for the analysis notebooks (numpy at import; matplotlib inside the drawing functions)
from drake_twin.viz.plots import (
    CalibrationBins,
    HypothesisGallery,
    MarkdownTable,
    PlotError,
    calibration_bins,
    hypothesis_gallery,
    markdown_tables,
    mask_overlay,
    mesh_points_W,
    project_to_image,
    read_markdown_tables,
    show_gallery,
    show_mesh,
    table_column,
    twin_points_W,
)

__all__ += [
    "CalibrationBins", "HypothesisGallery", "MarkdownTable", "PlotError", "calibration_bins", "hypothesis_gallery",
    "markdown_tables", "mask_overlay", "mesh_points_W", "project_to_image", "read_markdown_tables", "show_gallery",
    "show_mesh", "table_column", "twin_points_W",
]
