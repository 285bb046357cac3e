"""An agent's side of the shared plan (blf_ros.mission.PlanFollower): it takes the simulator's
PlanUpdates of its run from ``/swarm/plan``, applies them in version order to its own copy of the
plan, which its controller evaluates at every step, and answers each with a PlanAck. An update
it cannot apply (a command its copy refuses: never, if the copies agree) stops it, naming the
version. Started without a run id, it takes the run's from the first update, as from the first
state."""

from blf_core.errors import BlfError
from blf_swarm_msgs.msg import PlanAck, PlanUpdate

from blf_ros import interface as ri
from blf_ros import mission as rm


class PlanSide:
    """Mixin of the agent node: the plan's versions in, acknowledgements out."""

    def _init_plan(self, swarm, plan, scn):
        self.follower = rm.PlanFollower(plan, scn.n, scn.graph.agent_ids)
        self.plan_topic = swarm.plan
        self.pub_ack = self.create_publisher(PlanAck, swarm.plan_ack, ri.PLAN_QOS)
        self.create_subscription(PlanUpdate, swarm.plan, self.on_plan, ri.PLAN_QOS)

    def on_plan(self, m):
        if self.run.run_id is None:
            self.run.run_id = m.run_id  # started without a run id: the simulator that sends the plan
            self.adopted = True
            self.get_logger().info(f"agent {self.aid}: run id {m.run_id} (from the simulator's plan update)")
        if m.run_id != self.run.run_id:
            self.run.ours(m.run_id, self.plan_topic, None)
            return
        try:
            done = self.follower.offer(m)
        except BlfError as exc:
            self.fail(f"agent {self.aid}: cannot apply plan version {m.version}: {exc}")
            return
        for v in done:
            self.get_logger().info(f"agent {self.aid}: plan version {v} from t = {self.follower.plan.since:g} s")
        self.pub_ack.publish(rm.ack_message(self.run.run_id, self.aid, self.follower.version))
