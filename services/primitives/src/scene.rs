//! The 3D scene on zenoh: the robot-state publisher and the scene entities of
//! [`aip_cell::scene::SceneBuilder`], fed from the cell's keys and published on
//! `aip/{cell}/viz/tf`, `viz/scene`, `viz/handover_path` and `viz/log` in Foxglove's schemas (JSON).
//! The primitives service runs it beside the executive (`--tf-rate`, `--scene-rate`; `--no-scene`
//! turns it off); it only reads what any subscriber can read.

use aip_cell::CellLayout;
use aip_cell::scene::{SceneBuilder, SceneIn, SceneOptions, SceneOut};
use aip_msgs::topics;
use aip_node::Node;
use anyhow::{Result, anyhow};

/// Publishes the scene until `stop` turns true.
pub async fn run(node: &Node, layout: &CellLayout, opts: SceneOptions, mut stop: tokio::sync::watch::Receiver<bool>) -> Result<()> {
    let mut b = SceneBuilder::new(layout, opts).map_err(|e| anyhow!(e))?;
    let joints = node.subscriber(topics::ROBOT_JOINT_STATE).await?;
    let sim = node.subscriber(topics::SIM_SCENE).await?;
    let wrist = node.subscriber(topics::HUMAN_WRIST).await?;
    let point = node.subscriber(topics::PRIMITIVES_HANDOVER_POINT).await?;
    let recognition = node.subscriber(topics::PRIMITIVES_RECOGNITION).await?;
    let prediction = node.subscriber(topics::SEQUENCE_PREDICTION).await?;
    let action = node.subscriber(topics::TASK_ACTION).await?;
    let event = node.subscriber(topics::SIM_EVENT).await?;
    let command = node.subscriber(topics::ROBOT_COMMAND).await?;
    let executive = node.subscriber(topics::PRIMITIVES_EVENT).await?;
    let tf = node.publisher(topics::VIZ_TRANSFORMS).await?;
    let scene = node.publisher(topics::VIZ_SCENE).await?;
    let path = node.publisher(topics::VIZ_HANDOVER_PATH).await?;
    let log = node.publisher(topics::VIZ_LOG).await?;
    tracing::info!(tf_rate = opts.tf_rate, scene_rate = opts.scene_rate, "publishing the 3D scene on viz/*");
    loop {
        let out = tokio::select! {
            _ = stop.wait_for(|s| *s) => break,
            m = joints.recv() => match m { Some(m) => b.input(SceneIn::Joints(&m)), None => break },
            m = sim.recv() => match m { Some(m) => b.input(SceneIn::Sim(&m)), None => break },
            m = wrist.recv() => match m { Some(m) => b.input(SceneIn::Wrist(&m)), None => break },
            m = point.recv() => match m { Some(m) => b.input(SceneIn::Point(&m)), None => break },
            m = recognition.recv() => match m { Some(m) => b.input(SceneIn::Recognition(&m)), None => break },
            m = prediction.recv() => match m { Some(m) => b.input(SceneIn::Prediction(&m)), None => break },
            m = action.recv() => match m { Some(m) => b.input(SceneIn::Action(&m)), None => break },
            m = event.recv() => match m { Some(m) => b.input(SceneIn::Event(&m)), None => break },
            m = command.recv() => match m { Some(m) => b.input(SceneIn::Command(&m)), None => break },
            m = executive.recv() => match m { Some(m) => b.input(SceneIn::Executive(&m)), None => break },
        };
        for o in out {
            match o {
                SceneOut::Transforms(m) => tf.put(&m).await?,
                SceneOut::Scene(m) => scene.put(&m).await?,
                SceneOut::Path(m) => path.put(&m).await?,
                SceneOut::Log(m) => log.put(&m).await?,
            }
        }
    }
    tracing::info!(refused = b.refused, "3D scene stopped");
    Ok(())
}
