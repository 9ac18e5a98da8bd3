//! The embedded synthetic LiDAR benchmark (see issue "Workspace, LiDAR data layer ...").
