//! Targets of the robot family: the RTDE protocol parser (framing, both directions' messages,
//! recipe data) and the URScript compiler and interpreter, run on the controller simulator.

use arbitrary::{Arbitrary, Unstructured};
use cellflow_robot::kinematics::ur_arm::UR5E;
use cellflow_robot::rtde::protocol::{
    ClientMessage, ControlVersion, ControllerMessage, DEFAULT_MAX_PACKET, FrameBuffer, PacketType, TextLevel,
    TextMessage, encode_packet,
};
use cellflow_robot::rtde::recipe::{Recipe, VarType};
use cellflow_robot::rtde::variables;
use cellflow_robot::ur_rtde_sink::control_program::{ProgramParams, control_program};
use cellflow_robot::ur_sim::controller::Controller;

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// A recipe from the types a setup exchange named (unknown names refuse the recipe, as a
/// controller does).
fn recipe(id: u8, names: &[String], types: Vec<Option<VarType>>) -> Option<Recipe> {
    let types: Option<Vec<VarType>> = types.into_iter().collect();
    Some(Recipe { id, names: names.to_vec(), types: types? })
}

/// Splits the stream into packets (the input's first byte sets the read size, as a socket
/// hands over arbitrary pieces), decodes each as both directions' message and unpacks data
/// packages with the recipes the setups so far agreed on.
pub fn run_stream(input: &[u8]) -> Result<(), String> {
    let (&chunk, stream) = input.split_first().ok_or("empty input")?;
    let chunk = usize::from(chunk).max(1);
    let mut frames = FrameBuffer::new(DEFAULT_MAX_PACKET);
    let mut recipes: Vec<Recipe> = Vec::new();
    let mut refused = None;
    let mut decoded = 0usize;
    for piece in stream.chunks(chunk) {
        frames.push(piece);
        loop {
            let frame = match frames.next_frame() {
                Ok(Some(frame)) => frame,
                Ok(None) => break,
                // Out of step: the connection would be dropped here.
                Err(e) => return Err(err(e)),
            };
            let (ty, payload) = frame;
            match ClientMessage::decode(ty, &payload) {
                Ok(ClientMessage::SetupOutputs { names, .. }) => {
                    let types = names.iter().map(|n| variables::output_type(n)).collect();
                    recipes.extend(recipe(recipes.len() as u8 + 1, &names, types));
                }
                Ok(ClientMessage::SetupInputs { names }) => {
                    let types = names.iter().map(|n| variables::input_type(n)).collect();
                    recipes.extend(recipe(recipes.len() as u8 + 1, &names, types));
                }
                Ok(ClientMessage::Data { recipe, values }) => {
                    if let Some(r) = recipes.iter().find(|r| r.id == recipe) {
                        if let Ok(values) = r.unpack(&values) {
                            r.pack(&values).map_err(err)?;
                        }
                    }
                }
                Ok(_) => {}
                Err(e) => refused = Some(err(e)),
            }
            match ControllerMessage::decode(ty, &payload) {
                Ok(ControllerMessage::SetupOutputs { recipe: id, types })
                | Ok(ControllerMessage::SetupInputs { recipe: id, types }) => {
                    let names: Vec<String> = (0..types.len()).map(|i| format!("v{i}")).collect();
                    let types = types.iter().map(|t| VarType::from_wire_name(t)).collect();
                    recipes.extend(recipe(id, &names, types));
                }
                Ok(ControllerMessage::Data { recipe, values }) => {
                    if let Some(r) = recipes.iter().find(|r| r.id == recipe) {
                        let _ = r.unpack(&values);
                    }
                }
                Ok(_) => {}
                Err(e) => refused = Some(err(e)),
            }
            decoded += 1;
        }
    }
    match refused {
        Some(e) if decoded == 0 => Err(e),
        _ => Ok(()),
    }
}

fn names(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// A session as a client and a controller would exchange it, encoded by the protocol's own
/// encoders (the first byte is the read size).
pub fn stream_seeds() -> Vec<Vec<u8>> {
    let outputs = names(&["timestamp", "actual_q", "actual_qd", "runtime_state", "output_int_register_24"]);
    let inputs = names(&["input_int_register_24", "input_double_register_24", "input_bit_register_64"]);
    let client = vec![
        ClientMessage::RequestProtocolVersion(2),
        ClientMessage::GetUrcontrolVersion,
        ClientMessage::SetupOutputs { frequency: 500.0, names: outputs.clone() },
        ClientMessage::SetupInputs { names: inputs },
        ClientMessage::Start,
        ClientMessage::Data {
            recipe: 2,
            values: [7i32.to_be_bytes().to_vec(), 0.5f64.to_be_bytes().to_vec(), vec![1]].concat(),
        },
        ClientMessage::Text(TextMessage { message: "hello".into(), source: "fuzz".into(), level: TextLevel::Info }),
        ClientMessage::Pause,
    ];
    let controller = vec![
        ControllerMessage::ProtocolVersionAccepted(true),
        ControllerMessage::UrcontrolVersion(ControlVersion { major: 5, minor: 11, bugfix: 0, build: 1 }),
        ControllerMessage::SetupOutputs {
            recipe: 1,
            types: names(&["DOUBLE", "VECTOR6D", "VECTOR6D", "UINT32", "INT32"]),
        },
        ControllerMessage::SetupInputs { recipe: 2, types: names(&["INT32", "DOUBLE", "BOOL"]) },
        ControllerMessage::Started(true),
        ControllerMessage::Data { recipe: 1, values: vec![0; 8 + 48 + 48 + 4 + 4] },
        ControllerMessage::Text(TextMessage { message: "stop".into(), source: "ur".into(), level: TextLevel::Warning }),
        ControllerMessage::Paused(true),
    ];
    let client_bytes: Vec<u8> = client.iter().flat_map(ClientMessage::encode).collect();
    let controller_bytes: Vec<u8> = controller.iter().flat_map(ControllerMessage::encode).collect();
    let mut seeds = vec![
        [vec![255], client_bytes.clone()].concat(),
        [vec![7], controller_bytes.clone()].concat(),
        [vec![1], client_bytes[..client_bytes.len() / 2].to_vec()].concat(),
    ];
    for ty in PacketType::ALL {
        seeds.push([vec![64], encode_packet(ty, &[])].concat());
    }
    seeds
}

/// A message of either direction, drawn by `arbitrary`, to be encoded with the protocol's
/// encoders and framed back.
#[derive(Arbitrary, Debug)]
enum SessionMessage {
    Version(u16),
    GetVersion,
    SetupOutputs { frequency: f64, names: Vec<u8> },
    SetupInputs { names: Vec<u8> },
    Start,
    Pause,
    Data { recipe: u8, values: Vec<u8> },
    Text { message: String, source: String, level: u8 },
    Raw { ty: u8, payload: Vec<u8> },
}

const VARIABLE_NAMES: [&str; 10] = [
    "timestamp",
    "actual_q",
    "target_q",
    "runtime_state",
    "robot_status_bits",
    "safety_status_bits",
    "output_int_register_24",
    "input_int_register_24",
    "input_double_register_30",
    "input_bit_register_70",
];

/// Structured target: a session of messages drawn with `arbitrary`, encoded by the protocol's
/// encoders (variable names from the controller's table), framed, and parsed back.
pub fn run_session(input: &[u8]) -> Result<(), String> {
    let mut u = Unstructured::new(input);
    let chunk: u8 = u.arbitrary().map_err(err)?;
    let messages: Vec<SessionMessage> = u.arbitrary().map_err(err)?;
    let pick = |indices: &[u8]| -> Vec<String> {
        indices.iter().take(32).map(|i| VARIABLE_NAMES[usize::from(*i) % VARIABLE_NAMES.len()].to_string()).collect()
    };
    let level =
        |l: u8| [TextLevel::Exception, TextLevel::Error, TextLevel::Warning, TextLevel::Info][usize::from(l % 4)];
    let mut stream = vec![chunk];
    for message in messages.into_iter().take(64) {
        let bytes = match message {
            SessionMessage::Version(v) => ClientMessage::RequestProtocolVersion(v).encode(),
            SessionMessage::GetVersion => ClientMessage::GetUrcontrolVersion.encode(),
            SessionMessage::SetupOutputs { frequency, names } => {
                ClientMessage::SetupOutputs { frequency, names: pick(&names) }.encode()
            }
            SessionMessage::SetupInputs { names } => ClientMessage::SetupInputs { names: pick(&names) }.encode(),
            SessionMessage::Start => ClientMessage::Start.encode(),
            SessionMessage::Pause => ClientMessage::Pause.encode(),
            SessionMessage::Data { recipe, mut values } => {
                values.truncate(1024);
                ClientMessage::Data { recipe, values }.encode()
            }
            SessionMessage::Text { mut message, mut source, level: l } => {
                message.truncate(200);
                source.truncate(200);
                ClientMessage::Text(TextMessage { message, source, level: level(l) }).encode()
            }
            SessionMessage::Raw { ty, mut payload } => {
                payload.truncate(2048);
                let size = (payload.len() + 3) as u16;
                [size.to_be_bytes().to_vec(), vec![ty], payload].concat()
            }
        };
        stream.extend(bytes);
    }
    run_stream(&stream)
}

/// Control cycles each script runs for (each at most the interpreter's step budget per thread).
const SCRIPT_CYCLES: usize = 12;

/// Compiles `input` as a URScript program and, when it compiles, runs it on the controller
/// simulator for a few control cycles. Compile errors and program errors are refusals.
pub fn run_script(input: &[u8]) -> Result<(), String> {
    let text = String::from_utf8_lossy(input);
    let mut controller = Controller::new(
        UR5E,
        ControlVersion { major: 5, minor: 11, bugfix: 0, build: 0 },
        [0.0, -1.57, 1.57, -1.57, -1.57, 0.0],
    );
    controller.start_script(&text);
    for _ in 0..SCRIPT_CYCLES {
        controller.cycle();
    }
    let _ = controller.robot_state();
    match controller.program_error() {
        Some(e) => Err(e.to_string()),
        None => Ok(()),
    }
}

/// The sink's own program (at both priorities) and small scripts over the subset.
pub fn script_seeds() -> Vec<Vec<u8>> {
    let mut seeds = vec![
        control_program(&ProgramParams::normal_priority(500.0)),
        control_program(&ProgramParams::realtime_priority(125.0)),
    ];
    seeds.extend(
        [
            "def a():\n  x = 1\n  while x < 5:\n    x = x + 1\n    sync()\n  end\n  textmsg(\"x=\", x)\nend\n",
            "def b():\n  q = get_actual_joint_positions()\n  q[0] = q[0] + 0.01\n  servoj(q, 0, 0, 0.002, 0.1, 300)\n  stopj(2.0)\nend\n",
            "def c():\n  thread t():\n    while True:\n      write_output_integer_register(24, read_input_integer_register(24))\n      sync()\n    end\n  end\n  h = run t()\n  sleep(0.01)\n  kill h\nend\n",
            "def d():\n  p = get_actual_tcp_pose()\n  q = get_inverse_kin(p)\n  movej(q, a=1.0, v=0.5)\n  movel(pose_trans(p, p[0, 0, 0.01, 0, 0, 0]), a=0.5, v=0.1)\nend\n",
            "def e():\n  global g = [1, 2.5, True, \"s\"]\n  def f(n):\n    if n <= 0:\n      return 0\n    elif n == 1:\n      return 1\n    else:\n      return f(n - 1) + f(n - 2)\n    end\n  end\n  g[0] = f(10)\n  rtde_set_watchdog(\"input_int_register_24\", 10, \"pause\")\n  speedj([0.1, 0, 0, 0, 0, 0], 0.5, 0.1)\n  popup(\"done\", \"fuzz\", False, False, blocking=False)\nend\n",
        ]
        .map(str::to_string),
    );
    seeds.into_iter().map(String::into_bytes).collect()
}

/// Functions of the subset (and a few the interpreter does not provide), for generated scripts.
const FUNCTIONS: [&str; 24] = [
    "servoj",
    "speedj",
    "stopj",
    "stopl",
    "movej",
    "movel",
    "get_inverse_kin",
    "get_actual_joint_positions",
    "get_actual_tcp_pose",
    "get_actual_joint_speeds",
    "get_actual_tcp_speed",
    "read_input_integer_register",
    "read_input_float_register",
    "read_input_boolean_register",
    "write_output_integer_register",
    "write_output_float_register",
    "write_output_boolean_register",
    "rtde_set_watchdog",
    "textmsg",
    "popup",
    "sync",
    "sleep",
    "norm",
    "no_such_function",
];

const NAMES: [&str; 5] = ["x", "q", "p", "t", "n"];

/// Writes a URScript program from `arbitrary` choices: nested blocks, threads, functions and
/// calls of the subset with arguments of any type, all within a depth and size bound.
struct ScriptWriter<'a, 'b> {
    u: &'b mut Unstructured<'a>,
    out: String,
    budget: usize,
}

impl ScriptWriter<'_, '_> {
    fn pick<'s>(&mut self, options: &[&'s str]) -> arbitrary::Result<&'s str> {
        Ok(options[self.u.choose_index(options.len())?])
    }

    fn expr(&mut self, depth: usize) -> arbitrary::Result<String> {
        let leaf = depth >= 3 || self.budget == 0;
        let choice = if leaf { self.u.int_in_range(0..=4)? } else { self.u.int_in_range(0..=10)? };
        self.budget = self.budget.saturating_sub(1);
        Ok(match choice {
            0 => format!("{}", self.u.arbitrary::<i32>()?),
            1 => {
                let v: f64 = self.u.arbitrary()?;
                if v.is_finite() { format!("{v:?}") } else { "1e308".into() }
            }
            2 => self.pick(&["True", "False", "\"text\"", "0.5", "-1"])?.to_string(),
            3 | 4 => self.pick(&NAMES)?.to_string(),
            5 => {
                let n = self.u.int_in_range(0..=7)?;
                let items: arbitrary::Result<Vec<String>> = (0..n).map(|_| self.expr(depth + 1)).collect();
                format!("[{}]", items?.join(", "))
            }
            6 => {
                let items: arbitrary::Result<Vec<String>> = (0..6).map(|_| self.expr(depth + 1)).collect();
                format!("p[{}]", items?.join(", "))
            }
            7 => {
                let op = self.pick(&["+", "-", "*", "/", "%", "==", "!=", "<", "<=", ">", ">=", "and", "or"])?;
                format!("({} {op} {})", self.expr(depth + 1)?, self.expr(depth + 1)?)
            }
            8 => format!("{}({})", self.pick(&["not ", "-"])?, self.expr(depth + 1)?),
            9 => format!("{}[{}]", self.pick(&NAMES)?, self.expr(depth + 1)?),
            _ => self.call(depth + 1)?,
        })
    }

    fn call(&mut self, depth: usize) -> arbitrary::Result<String> {
        let name = self.pick(&FUNCTIONS)?;
        let n = self.u.int_in_range(0..=6)?;
        let mut args = Vec::new();
        for _ in 0..n {
            args.push(self.expr(depth)?);
        }
        if self.u.ratio(1, 4)? {
            args.push(format!("{}={}", self.pick(&["a", "v", "t", "r", "blocking"])?, self.expr(depth)?));
        }
        Ok(format!("{name}({})", args.join(", ")))
    }

    fn line(&mut self, indent: usize, text: &str) {
        self.out.push_str(&"  ".repeat(indent));
        self.out.push_str(text);
        self.out.push('\n');
    }

    fn block(&mut self, indent: usize) -> arbitrary::Result<()> {
        let n = self.u.int_in_range(1..=5)?;
        for _ in 0..n {
            self.statement(indent)?;
        }
        Ok(())
    }

    fn statement(&mut self, indent: usize) -> arbitrary::Result<()> {
        let nested = indent < 4 && self.budget > 0;
        let choice = if nested { self.u.int_in_range(0..=12)? } else { self.u.int_in_range(0..=5)? };
        self.budget = self.budget.saturating_sub(1);
        match choice {
            0 | 1 => {
                let (name, value) = (self.pick(&NAMES)?, self.expr(0)?);
                let scope = self.pick(&["", "", "global ", "local "])?;
                self.line(indent, &format!("{scope}{name} = {value}"));
            }
            2 => {
                let (name, index, value) = (self.pick(&NAMES)?, self.expr(1)?, self.expr(0)?);
                self.line(indent, &format!("{name}[{index}] = {value}"));
            }
            3 => {
                let call = self.call(0)?;
                self.line(indent, &call);
            }
            4 => self.line(indent, "sync()"),
            5 => {
                let word = self.pick(&["break", "continue", "return", "halt", "enter_critical", "exit_critical"])?;
                self.line(indent, word);
            }
            6 | 7 => {
                let cond = self.expr(0)?;
                self.line(indent, &format!("if {cond}:"));
                self.block(indent + 1)?;
                if self.u.ratio(1, 2)? {
                    let cond = self.expr(0)?;
                    self.line(indent, &format!("elif {cond}:"));
                    self.block(indent + 1)?;
                }
                if self.u.ratio(1, 2)? {
                    self.line(indent, "else:");
                    self.block(indent + 1)?;
                }
                self.line(indent, "end");
            }
            8 | 9 => {
                let cond = self.expr(0)?;
                self.line(indent, &format!("while {cond}:"));
                self.block(indent + 1)?;
                self.line(indent, "end");
            }
            10 => {
                let name = self.pick(&["worker", "watcher"])?;
                self.line(indent, &format!("thread {name}():"));
                self.block(indent + 1)?;
                self.line(indent, "end");
                let handle = self.pick(&NAMES)?;
                self.line(indent, &format!("{handle} = run {name}()"));
                let end = self.pick(&["join", "kill"])?;
                self.line(indent, &format!("{end} {handle}"));
            }
            _ => {
                let name = self.pick(&["f", "g"])?;
                let param = self.pick(&NAMES)?;
                self.line(indent, &format!("def {name}({param}):"));
                self.block(indent + 1)?;
                let value = self.expr(0)?;
                self.line(indent + 1, &format!("return {value}"));
                self.line(indent, "end");
                let arg = self.expr(0)?;
                self.line(indent, &format!("x = {name}({arg})"));
            }
        }
        Ok(())
    }
}

/// Structured target: a program written from `arbitrary` choices by [`ScriptWriter`], then
/// compiled and run as [`run_script`] does.
pub fn run_generated_script(input: &[u8]) -> Result<(), String> {
    let mut u = Unstructured::new(input);
    let mut writer = ScriptWriter { u: &mut u, out: String::from("def fuzz():\n"), budget: 200 };
    // Running out of input ends the program where it is; what was written still runs.
    let _ = writer.block(1);
    writer.out.push_str("end\n");
    run_script(writer.out.as_bytes())
}
